"""The design-study report: Markdown (and HTML) with figures, certificate, metrics and Monte Carlo fractions.

:func:`write_report` is called by :func:`idkit.pipeline.run_pipeline` with the
results of the four steps; :func:`figures` writes the PNG figures on their
own (the notebooks use it too); :func:`markdown_to_html` renders it with
markdown-it-py (CommonMark and tables), and :func:`pipeline_comments` reads the
pipeline file's comments with tomlkit.

The report is written for a reader who did not run the study: it starts with
the outcome of each step, gives every number with its unit
(:mod:`idkit.reporting.units`), explains each figure in one sentence, states
each choice of the pipeline file (quoting the comment its author wrote beside
it), and links to the files it sits beside and to the documentation.
"""
from __future__ import annotations

import html
import math
import os
import re
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from idkit.reporting.style import save_png
from idkit.reporting.units import DIMENSIONLESS, metric_units, run_units

__all__ = ["figures", "write_report", "markdown_to_html", "certificate_lines", "fraction_table", "fit_of",
           "pipeline_comments", "docs_dir", "slug"]

_DOCS = (("docs/pipeline.md", "the pipeline and the Monte Carlo"), ("docs/identification.md", "identification"),
         ("docs/certificates.md", "certificates"), ("docs/reproductions.md", "what each paper claims and what idkit measures"))


def _fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f"{f:.{digits}g}" if math.isfinite(f) else str(f)
    return str(v)


def _with_unit(v: Any, unit: str | None, digits: int = 4) -> str:
    s = _fmt(v, digits)
    return s if unit in (None, "", DIMENSIONLESS) or s == "-" else f"{s} {unit}"


def _unit_cell(unit: str | None) -> str:
    return unit if unit else "(not declared)"


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    lines = ["| " + " | ".join(h.replace("|", "\\|") for h in header) + " |",
             "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(_fmt(c).replace("|", "\\|") for c in r) + " |" for r in rows]
    return lines


def docs_dir() -> Path | None:
    """The ``docs/`` folder of the idkit source tree, or None for an installed package without it."""
    d = Path(__file__).resolve().parents[2] / "docs"
    return d if d.is_dir() else None


def fit_of(identification: Mapping[str, Any], base: str | Path | None = None) -> tuple[Any, str]:
    """Measured and simulated outputs of an identification (``result.json``), for the fit figures.

    The model is simulated with the estimates on the first log of the
    identification (``info.data_files``) with its hold, through
    :func:`idkit.api.predict` (the initial state is fitted again, as ``idkit
    predict`` does).

    Parameters
    ----------
    identification : mapping
        ``result.json`` content.
    base : path, optional
        Folder a relative log path is relative to.

    Returns
    -------
    (Prediction or None, str)
        The prediction, or None and the reason it could not be made.
    """
    from idkit.errors import DataError, DesignError, ModelError

    info = identification.get("info", {})
    files = list(info.get("data_files") or ([info["data"]] if info.get("data") else []))
    if not files:
        return None, "the result names no log"
    path = Path(files[0])
    if not path.is_absolute() and base is not None:
        path = Path(base) / path
    if not path.exists():
        return None, f"the log {files[0]} is not found"
    try:
        from idkit.api import predict
        from idkit.results import report_from_json

        rep = report_from_json(identification, None)
        pred = predict(identification["model"], rep, str(path), options=dict(info.get("options") or {}),
                       hold=(info.get("holds") or [info.get("hold")])[0])
    except (DataError, DesignError, ModelError, KeyError, TypeError, ValueError) as exc:
        return None, f"the model could not be re-simulated on the log ({exc})"
    return pred, ""


def figures(out_dir: str | Path, *, nominal: Any = None, mc_metrics: Mapping[str, Any] | None = None,
            samples: Any = None, summary: Mapping[str, Any] | None = None,
            identification: Mapping[str, Any] | None = None,
            references: Sequence[str] = (), run: Any = None, units: Mapping[str, str] | None = None,
            prediction: Any = None, gain_box: Mapping[str, Sequence[float]] | None = None) -> dict[str, Path]:
    """Write the report's PNG figures; returns ``{key: path}``.

    Parameters
    ----------
    out_dir : path
        Folder of the PNG files.
    nominal : SimulationResult, optional
        Nominal closed loop, with ``run``: ``nominal_tracking.png`` (tracked
        outputs and references, errors, inputs, with limits and the transient).
    mc_metrics : dict, optional
        Monte Carlo metrics (:func:`idkit.simulation.runner.simulate_samples` layout):
        ``mc_tracking.png`` and ``mc_constraints.png`` (histograms on axes chosen
        from the data, bounds drawn or named when off scale).
    samples : Samples, optional
        With ``mc_metrics``: ``mc_gains.png``, the gain (or first two
        parameter) samples marked by whether every bound was met, with ``gain_box``.
    summary : dict, optional
        From :func:`idkit.simulation.montecarlo.summarize` (bounds).
    identification : dict, optional
        Identification result: ``identified.png`` (estimates and 95 % intervals in their units).
    references : sequence of str
        Recorded reference signals.
    run : Run, optional
        The nominal run (units, plant and controller names).
    units : mapping, optional
        ``name -> unit`` (default: :func:`idkit.reporting.units.run_units` of ``run``).
    prediction : Prediction, optional
        :func:`fit_of`'s prediction: ``fit.png`` (measured against simulated) and
        ``residuals.png`` (with the residual analysis of ``identification``).
    gain_box : mapping, optional
        Certified box drawn on ``mc_gains.png``.
    """
    from idkit.reporting import study_plots as sp

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    u: dict[str, str] = dict(run_units(run)) if run is not None else {}
    u.update(units or {})
    files: dict[str, Path] = {}

    def save(fig: Any, key: str) -> None:
        if fig is not None:
            files[key] = save_png(fig, out / f"{key}.png")

    if identification is not None:
        pu = dict(u)
        if run is not None and identification.get("model") == run.plant.name:
            pu.update({p.name: p.unit for p in run.plant.parameters})
        save(sp.plot_identified(identification, pu), "identified")
        if prediction is not None:
            analysis = {}
            ds = (identification.get("residuals") or {}).get("datasets") or []
            if ds:
                analysis = dict(ds[0].get("outputs") or {})
            noise = dict(identification.get("info", {}).get("noise_std") or {})
            save(sp.plot_fit(prediction.time, prediction.measured, prediction.predicted, units=pu, noise_std=noise,
                             nrmse=prediction.nrmse_percent,
                             title=f"Identification of {identification.get('model')}: measured outputs and the "
                                   "model simulated with the estimates"), "fit")
            save(sp.plot_residuals(prediction.time, prediction.measured, prediction.predicted, units=pu,
                                   analysis=analysis), "residuals")
    if nominal is not None and run is not None:
        save(sp.plot_nominal(nominal, run, references, u), "nominal_tracking")
    if mc_metrics is not None:
        save(sp.plot_mc_histograms(mc_metrics, summary, u, "tracking"), "mc_tracking")
        save(sp.plot_mc_histograms(mc_metrics, summary, u, "constraints"), "mc_constraints")
        if samples is not None:
            ok = sp.samples_meeting_bounds(mc_metrics, summary)
            design: dict[str, float] = {}
            if run is not None:  # the run's gains: the controller's declared values, then the design's
                design = {p.name: float(p.nominal) for p in run.controller.gains}
                design.update({k: float(v) for k, v in dict(getattr(run, "gains", {}) or {}).items()})
            save(sp.plot_mc_gains(samples, ok, gain_box, u, design), "mc_gains")
    return files


def pipeline_comments(path: str | Path) -> dict[str, str]:
    """Comments a pipeline file's author wrote beside (or just above) each key, as Markdown: ``"table.key" -> text``.

    The file is parsed by tomlkit, which keeps the comments (data, never executed).  A key with
    a comment on its own line gives that line quoted as code (``t_final = 2.0  # s: ...``);
    otherwise the comment lines right above the key are joined and the assignment quoted after
    them.  Keys without a comment, keys outside a table, and a file that cannot be read or parsed
    give nothing.

    Parameters
    ----------
    path : path
        The pipeline TOML file.
    """
    import tomlkit

    try:
        doc = tomlkit.parse(Path(path).read_text())
    except (OSError, UnicodeDecodeError, tomlkit.exceptions.TOMLKitError):
        return {}
    out: dict[str, str] = {}
    _table_comments(doc, "", out)
    return out


def _table_comments(container: Any, prefix: str, out: dict[str, str]) -> None:
    """Add the comments of ``container``'s keys (``prefix.key``) to ``out``; nested tables recursively."""
    from tomlkit.items import AoT, Comment, Table, Whitespace

    above: list[str] = []
    for key, item in container.body:
        if isinstance(item, Table):
            _table_comments(item.value, f"{prefix}{key.key}.", out)
            above = []
        elif isinstance(item, Comment):
            above.append(item.trivia.comment.lstrip("#").strip())
        elif isinstance(item, Whitespace):  # blank lines keep the comment above for the next key
            continue
        elif key is not None and prefix and not isinstance(item, AoT):
            line = (f"{key.as_string().strip()} {key.sep.strip()} {item.as_string()}"
                    f"{item.trivia.comment_ws}{item.trivia.comment}").strip()
            if item.trivia.comment:  # the line itself, quoted: its comment often starts with the value's unit
                out[prefix + key.key] = f"`{line}`"
            elif above:
                out[prefix + key.key] = " ".join(above).strip() + f" (`{line}`)"
            above = []


def certificate_lines(cert: Mapping[str, Any]) -> list[str]:
    """Markdown lines summarising a certificate (verdict, conditions, Riccati, gain box, findings).

    The verdict is the line ``idkit verify`` prints (:func:`idkit.certification.summary.verdict_line`:
    the design file or "for a modified design", the identified ranges, the assumptions), then one
    line per deviation; every string from the certificate escaped.
    """
    from idkit.certification.summary import deviation_lines, shown, verdict_line

    lines = [f"**Verdict: {shown(cert.get('verdict', '?')).upper()}**: {verdict_line(cert)}", ""]
    devs = deviation_lines(cert, indent="")
    if devs:
        lines += [f"- {d}" for d in devs] + [""]
    conds = cert.get("conditions", [])
    if conds:
        rows = [[c["id"], f"`{c['expression']}`", c.get("value"),
                 {True: "holds", False: "FAILS", None: "undecided"}[c.get("holds")]] for c in conds]
        lines += _table(["condition", "expression", "margin", "rigorous verdict"], rows) + [""]
    for r in cert.get("riccati", []):
        lines.append(f"- Riccati `{r.get('equation')}`: solution exists {_fmt(r.get('solution_exists'))}, "
                     f"P > 0 {_fmt(r.get('positive_definite'))}, stabilising {_fmt(r.get('stabilizing'))}, "
                     f"residual {_fmt(r.get('residual'))}")
    gs = cert.get("gain_set", {})
    if gs.get("box"):
        lines.append("")
        lines.append(f"Certified gain box ({'verified by interval bisection' if gs.get('verified') else 'NOT verified'}):")
        lines.append("")
        lines += _table(["gain", "lower", "upper"], [[g, lo, hi] for g, (lo, hi) in gs["box"].items()])
    elif gs.get("reason"):
        lines.append(f"- No certified gain box: {gs['reason']}")
    if cert.get("findings"):
        lines += ["", "Findings:", ""] + [f"- {f}" for f in cert["findings"]]
    return lines


def _verdict_of(cert: Mapping[str, Any]) -> str:
    """The verdict line of ``idkit verify`` (escaped), for the report's summary."""
    from idkit.certification.summary import verdict_line

    return verdict_line(cert)


def fraction_table(summary: Mapping[str, Any], units: Mapping[str, str] | None = None) -> list[str]:
    """Markdown table of the fraction of Monte Carlo samples meeting each constraint and bound.

    Parameters
    ----------
    summary : mapping
        :func:`idkit.simulation.montecarlo.summarize` output.
    units : mapping, optional
        ``name -> unit`` of the constrained signals and errors.
    """
    u = dict(units or {})
    rows: list[list[Any]] = [["finite run", "-", "-", f"{100 * summary['finite']:.1f} %"]]
    for n, c in summary.get("constraints", {}).items():
        rows.append([f"constraint max {n}", f"<= {_with_unit(c['limit'], u.get(n))}", _with_unit(c["worst"], u.get(n)),
                     f"{100 * c['fraction_met']:.1f} %"])
    for n, c in summary.get("state_bounds", {}).items():
        rows.append([f"max abs {n}", f"<= {_with_unit(c['bound'], u.get(n))}", _with_unit(c["worst"], u.get(n)),
                     f"{100 * c['fraction_met']:.1f} %"])
    for n, c in summary.get("tracking", {}).items():
        rows.append([f"max abs {n} after transient", f"<= {_with_unit(c['bound'], u.get(n))}",
                     _with_unit(c["worst"], u.get(n)), f"{100 * c['fraction_met']:.1f} %"])
    for n, c in summary.get("rmse", {}).items():
        rows.append([f"RMSE of {n}", f"<= {_with_unit(c['bound'], u.get(n))}", _with_unit(c["worst"], u.get(n)),
                     f"{100 * c['fraction_met']:.1f} %"])
    return _table(["requirement", "bound", "worst sample", "samples meeting it"], rows)


def _figure(L: list[str], figs: Mapping[str, Path], key: str, caption: str, sentence: str) -> None:
    if key in figs:
        L += [f"![{caption}]({key}.png)", "", f"*Figure ({key}.png):* {sentence}", ""]


def _fit_lines(identification: Mapping[str, Any], units: Mapping[str, str]) -> list[str]:
    """Fit table (RMSE, noise, their ratio, NRMSE) and the sentence that reads the NRMSE."""
    fit = identification.get("fit", {})
    rmse = fit.get("rmse") or {}
    if not rmse:
        return []
    nrmse = fit.get("nrmse_percent") or {}
    noise = identification.get("info", {}).get("noise_std") or {}
    rows, lines = [], []
    high = []
    for n, v in rmse.items():
        nz = noise.get(n)
        ratio = v / nz if nz else None
        nr = nrmse.get(n)
        spread = 100 * v / nr if nr else None  # std of the measured output
        rows.append([n, _unit_cell(units.get(n)), v, nz, ratio, spread, nr])
        if nr is not None and nr > 20 and ratio is not None and ratio < 1.2:
            high.append((n, nr, spread, nz, units.get(n)))
    lines += _table(["output", "unit", "RMSE", "noise std (estimated)", "RMSE / noise", "std of the measured output",
                     "NRMSE [%]"], rows) + [""]
    lines += ["NRMSE = RMSE / standard deviation of the measured output, in %. It reads as the share of the "
              "output's variation the model leaves unexplained *only* when the noise is small against that "
              "variation. RMSE / noise close to 1 means the residual is as large as the measurement noise: the "
              "model explains everything but the noise.", ""]
    for n, nr, spread, nz, unit in high:
        lines += [f"- {n}: NRMSE {nr:.3g} % is not a failed fit. Its RMSE equals the noise level "
                  f"({_with_unit(nz, unit)}) and the measured {n} itself varies by only "
                  f"{_with_unit(spread, unit)} (std), so the noise is most of the signal; the residual test "
                  f"below checks that what is left is white noise."]
    if high:
        lines.append("")
    return lines


def _residual_lines(identification: Mapping[str, Any]) -> list[str]:
    ds = (identification.get("residuals") or {}).get("datasets") or []
    if not ds:
        return []
    rows = []
    for n, a in (ds[0].get("outputs") or {}).items():
        w = a.get("whiteness") or {}
        cc = a.get("cross_correlation") or {}
        cmax = max((c.get("max_abs", 0.0) for c in cc.values()), default=None)
        cband = max((c.get("bound99", 0.0) for c in cc.values()), default=None)
        rows.append([n, a.get("fit_percent"), w.get("p_value"), {True: "yes", False: "NO"}.get(w.get("white"), "-"),
                     cmax, cband])
    return _table(["output", "fit [%]", "whiteness p-value", "white at 1 %", "max |cross-corr. with inputs|",
                   "99 % band"], rows) + [""]


def write_report(out_dir: str | Path, *, title: str, identification: Mapping[str, Any],
                 certificate: Mapping[str, Any], run: Any, nominal: Any, montecarlo: Mapping[str, Any],
                 mc_metrics: Mapping[str, Any], samples: Any, description: str = "", pipeline_file: str = "",
                 fmt: str = "both", plots: bool = True, timings: Mapping[str, float] | None = None,
                 prediction: Any = None, link_base: str | Path | None = None) -> Path:
    """Write ``report.md`` (and ``report.html`` for ``fmt`` "html"/"both") with its figures into ``out_dir``.

    Parameters
    ----------
    out_dir : path
        Folder of the report and its figures.
    title, description, pipeline_file : str
        Heading, introduction and the pipeline file named in the report (its
        comments are quoted as the reasons of the choices).
    identification, certificate : dict
        ``identification.json`` and ``certificate.json`` contents.
    run, nominal : Run, SimulationResult
        The nominal closed loop and its result.
    montecarlo : dict
        ``montecarlo.json`` content (with ``summary`` from :func:`idkit.simulation.montecarlo.summarize`).
    mc_metrics : dict
        Per-sample metrics of the Monte Carlo.
    samples : Samples
        The drawn samples.
    fmt : {"markdown", "html", "both"}
        Formats to write.
    plots : bool
        Draw the figures.
    timings : dict, optional
        Wall time per step [s].
    prediction : Prediction, optional
        Measured against simulated outputs of the identification (default:
        computed by :func:`fit_of` from the log the result names).
    link_base : path, optional
        Folder the report will finally sit in, for the relative links to the
        docs (default: ``out_dir``; the pipeline writes into a staging folder
        beside the final one, which gives the same relative links).

    Returns
    -------
    Path
        The Markdown report (written in every format, the HTML is its rendering).
    """
    out = Path(out_dir)
    summary = montecarlo["summary"]
    u = run_units(run)
    pu = dict(u)
    if identification.get("model") == run.plant.name:
        pu.update({p.name: p.unit for p in run.plant.parameters})
    base = Path(pipeline_file).resolve().parent if pipeline_file else None
    why_no_fit = ""
    if prediction is None and plots:
        prediction, why_no_fit = fit_of(identification, base)
    figs = figures(out, nominal=nominal, mc_metrics=mc_metrics, samples=samples, summary=summary,
                   identification=identification, references=[n for n, _ in run.controller.reference_names],
                   run=run, units=pu, prediction=prediction, gain_box=montecarlo.get("gain_box")) if plots else {}
    notes = pipeline_comments(pipeline_file) if pipeline_file else {}
    mu = metric_units(run, nominal.metrics)
    m = nominal.metrics
    L: list[str] = [f"# {title}", ""]
    if description:
        L += [description.strip(), ""]

    # at a glance
    verdict = identification.get("verdict") or {}
    viol = [c["name"] for c in m["constraints"] if c["violated"]]
    L += ["## At a glance", ""]
    L += [f"- **Identification**: {'accepted' if verdict.get('accepted', True) else 'REJECTED'}"
          + (f" ({'; '.join(verdict.get('reasons') or [])})" if verdict.get("reasons") else "")
          + f"; {sum(not e['fixed'] for e in identification['parameters'].values())} parameters estimated.",
          f"- **Certificate**: {_verdict_of(certificate)}"
          + (" with a verified gain box." if certificate.get("gain_set", {}).get("verified") else "."),
          f"- **Nominal closed loop**: " + ", ".join(f"{k} RMSE {_with_unit(v, mu['tracking_rmse'].get(k))}"
                                                  for k, v in m["tracking_rmse"].items())
          + f"; constraints violated: {', '.join(viol) if viol else 'none'}.",
          f"- **Monte Carlo**: {montecarlo['n']} samples; "
          + "; ".join(f"{n} met by {100 * c['fraction_met']:.1f} %"
                      for grp in ("constraints", "state_bounds", "tracking", "rmse")
                      for n, c in summary.get(grp, {}).items())
          + f"; finite {100 * summary['finite']:.1f} %.", ""]
    if pipeline_file:
        L += [f"Pipeline file: `{pipeline_file}`. Reproduce: `idkit run {pipeline_file} --out DIR`.", ""]

    # 1. identification
    info = identification.get("info", {})
    L += ["## 1. Identification", "",
          f"Model `{identification.get('model')}` fitted to `{info.get('data')}` ({info.get('samples')} samples, "
          f"input hold {info.get('hold')}"
          + (f": {notes['identify.hold']}" if notes.get("identify.hold") else "") + ").", ""]
    if notes.get("identify.free"):
        L += [f"Why these parameters are free: {notes['identify.free']}", ""]
    rows = []
    for n, e in identification["parameters"].items():
        if e["fixed"]:
            continue
        ci = e.get("ci95") or [None, None]
        rel = 100 * max(e["value"] - ci[0], ci[1] - e["value"]) / abs(e["value"]) if ci[0] is not None and e["value"] \
            else None
        rows.append([n, _unit_cell(pu.get(n)), e["value"], e.get("std"), ci[0], ci[1], rel])
    L += _table(["parameter", "unit", "estimate", "std", "95 % low", "95 % high", "+- [% of estimate]"], rows) + [""]
    fixed = [n for n, e in identification["parameters"].items() if e["fixed"]]
    if fixed:
        pars = identification["parameters"]
        L += ["Held at the model's nominal values: " + ", ".join(f"{n} = {_with_unit(pars[n]['value'], pu.get(n))}"
                                                             for n in fixed) + ".", ""]
    L += _fit_lines(identification, pu)
    sol = identification.get("solver", {})
    ident = identification.get("identifiability", {})
    L += [f"Solver: {sol.get('status')} after {sol.get('iterations')} iterations; condition number of the scaled "
          f"sensitivities {_fmt(ident.get('condition_number'))} (the identifiability check before the fit).", ""]
    _figure(L, figs, "identified", "identified parameters",
            "each free parameter's estimate with its 95 % Gauss-Newton interval, in the parameter's own unit.")
    _figure(L, figs, "fit", "measured against simulated",
            "the measured outputs (grey) and the model simulated with the estimates on the same input (orange); "
            "the legend gives each output's RMSE against its noise level.")
    if plots and "fit" not in figs and why_no_fit:
        L += [f"No measured-against-simulated figure: {why_no_fit}.", ""]
    L += _residual_lines(identification)
    _figure(L, figs, "residuals", "residuals",
            "measured minus simulated over time (left) and the residual's autocorrelation (right): bars inside the "
            "green 99 % band mean the residual is white, i.e. the model left no structure unexplained.")

    # 2. certificate
    L += ["## 2. Certificate (with the identified intervals)", "",
          "The paper's gain conditions are checked over the identified 95 % intervals instead of the paper's "
          "parameter ranges; each margin is positive when its condition holds, and the verdict is proved in "
          "ball arithmetic, not read from floating point.", ""] + certificate_lines(certificate) + [""]

    # 3. nominal closed loop
    L += ["## 3. Closed loop at the design gains", "",
          f"Run `{run.label}` ({run.controller.name} on {run.plant.name}), {run.t_final:g} s at dt = {run.dt:g} s, "
          f"plant at the identified values.", ""]
    for key, what in (("simulate.t_final", "Horizon"), ("design.overrides", "Step size"),
                      ("design.identified_into", "Identified values used")):
        if notes.get(key):
            L += [f"- {what}: {notes[key]}"]
    if any(notes.get(k) for k in ("simulate.t_final", "design.overrides", "design.identified_into")):
        L.append("")
    rows = [[n, _unit_cell(mu["tracking_rmse"].get(n)), v, m["tracking_max_after_transient"].get(n)]
            for n, v in m["tracking_rmse"].items()]
    L += _table(["error", "unit", "RMSE", f"max after the {m['transient_s']:g} s transient"], rows) + [""]
    if m["constraints"]:
        L += _table(["constraint", "unit", "limit", "max", "violated"],
                    [[c["name"], _unit_cell(mu["constraints"].get(c["name"], u.get(c["name"]))), c["limit"], c["max"],
                      c["violated"]] for c in m["constraints"]]) + [""]
    L += ["Control energy (integral of u^2 dt): "
          + ", ".join(f"{k} {_with_unit(v, mu['control_energy'].get(k))}" for k, v in m["control_energy"].items())
          + f"; finite: {_fmt(m['finite'])}.", ""]
    _figure(L, figs, "nominal_tracking", "nominal closed loop",
            f"the tracked output against its reference (dashed), the tracking error and the input over the "
            f"{run.t_final:g} s run; the grey band is the {m['transient_s']:g} s transient left out of the "
            "'max after transient' figures, red dotted lines are limits.")

    # 4. Monte Carlo
    par = montecarlo["parameters"]
    L += ["## 4. Monte Carlo", "",
          f"{montecarlo['n']} samples (seed {montecarlo['seed']}), {montecarlo['t_final']:g} s each.", ""]
    if abs(float(montecarlo["t_final"]) - float(run.t_final)) > 1e-12:
        reason = notes.get("montecarlo.t_final")
        L += [f"- Horizon: each sample runs {montecarlo['t_final']:g} s, the nominal run {run.t_final:g} s "
              f"(pipeline `[montecarlo] t_final` against `[simulate] t_final`). "
              + (f"The pipeline file gives the reason: {reason}." if reason else
                 "The pipeline file gives no reason for the difference.")
              + f" The requirements after the {m['transient_s']:g} s transient are measured over the shorter window."]
    L += [f"- Plant parameters {', '.join(par['names']) or 'none'}: normal around the estimates with "
          + ("the identification's covariance" if par["source"] == "covariance" else
             "independent components from the reported standard deviations (the identification gave no covariance)")
          + (f", truncated to the model bounds ({par['rejected']} draws rejected)" if par.get("rejected") else "")
          + ".",
          "- Gains: " + (", ".join(f"{g} uniform in [{_fmt(lo)}, {_fmt(hi)}]" for g, (lo, hi) in
                                   montecarlo["gain_box"].items()) + " (the certified box)"
                         if montecarlo["gain_box"] else "at the design values (no certified box sampled)") + "."]
    for key, what in (("montecarlo.samples", "Number of samples"), ("montecarlo.tracking_bounds", "Requirement"),
                      ("montecarlo.processes", "Execution")):
        if notes.get(key):
            L += [f"- {what}: {notes[key]}"]
    L.append("")
    L += fraction_table(summary, u) + [""]
    pct = summary.get("percentiles", {})
    for src, lab in (("tracking_rmse", "RMSE"), ("tracking_max_after_transient", "max |e| after transient")):
        for n, (p5, p50, p95) in pct.get(src, {}).items():
            un = u.get(n)
            L.append(f"- {lab} of {n}: 5 % {_with_unit(p5, un)}, median {_with_unit(p50, un)}, "
                     f"95 % {_with_unit(p95, un)}")
    L.append("")
    _figure(L, figs, "mc_tracking", "Monte Carlo tracking",
            "how the samples' tracking errors are distributed (axis chosen from the data, logarithmic when they "
            "span decades); the requirement is drawn, or named when it lies far off the scale.")
    _figure(L, figs, "mc_constraints", "Monte Carlo constraints",
            "the largest value each sample reached of each constrained signal, against its limit.")
    _figure(L, figs, "mc_gains", "Monte Carlo samples",
            "where the sampled gains lie in the certified box (blue rectangle) around the design gains (star), "
            "marked by whether the sample met "
            "every requirement (the draws are uniform on linear scales, so on log axes they gather at the upper ends).")

    # files and docs
    L += ["## Files and documentation", ""]
    here = [("identification.json", "the identification result (`idkit predict --params` reads it)"),
            ("certificate.json", "the certificate (re-check: `idkit verify certificate.json`)"),
            ("nominal_metrics.json", "metrics of the nominal run"),
            ("nominal_trajectory.csv", "the nominal trajectory, one column per signal"),
            ("montecarlo.json", "the Monte Carlo set-up and summary"),
            ("montecarlo_samples.csv", "one row per sample: drawn values and metrics")]
    for f, what in here:
        if (out / f).exists():
            L.append(f"- [{f}]({f}): {what}")
    for key in figs:
        L.append(f"- [{key}.png]({key}.png)")
    dd = docs_dir()
    if dd is not None:
        rel_from = Path(link_base) if link_base is not None else out
        for f, what in _DOCS:
            target = dd.parent / f
            if target.exists():
                L.append(f"- [{f}]({Path(os.path.relpath(target, rel_from.resolve())).as_posix()}): {what}")
    L.append("")
    if timings:
        L += ["Wall times: " + ", ".join(f"{k.replace('_s', '')} {v:.1f} s" for k, v in timings.items())
              + f"; Monte Carlo backend {montecarlo.get('backend')}, {montecarlo.get('chunks')} chunks.", ""]
    heads = [ln[3:] for ln in L if ln.startswith("## ")]
    toc = ["Contents: " + " · ".join(f"[{h}](#{slug(h)})" for h in heads), ""]
    first = next(i for i, ln in enumerate(L) if ln.startswith("## "))
    L = L[:first] + toc + L[first:]
    text = "\n".join(L)
    md = out / "report.md"
    md.write_text(text)
    if fmt in ("html", "both"):
        (out / "report.html").write_text(markdown_to_html(text, title=title))
    return md


def slug(heading: str) -> str:
    """Anchor of a heading: lower case, words joined by ``-`` (``"1. Identification"`` -> ``1-identification``)."""
    return "-".join(re.findall(r"[a-z0-9]+", heading.lower()))


def markdown_to_html(text: str, title: str = "report") -> str:
    """Render the report's Markdown as a standalone HTML page (markdown-it-py, CommonMark with tables).

    Raw HTML in the text is escaped, not passed through (the report quotes the pipeline file's
    comments); headings get the ids of :func:`slug`, so the table of contents links to them.

    Parameters
    ----------
    text : str
        The Markdown.
    title : str
        The page title.
    """
    from markdown_it import MarkdownIt

    md = MarkdownIt("commonmark", {"html": False}).enable("table")
    tokens = md.parse(text)
    for k, tok in enumerate(tokens):
        if tok.type == "heading_open" and k + 1 < len(tokens):
            tok.attrSet("id", slug(tokens[k + 1].content))
    body = md.renderer.render(tokens, md.options, {})
    head = ["<!DOCTYPE html>", "<html><head><meta charset='utf-8'>", f"<title>{html.escape(title)}</title>",
            "<style>body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em}"
            "table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:2px 8px}"
            "img{max-width:100%}code{background:#f3f3f3}</style></head><body>"]
    return "\n".join(head) + "\n" + body + "</body></html>\n"
