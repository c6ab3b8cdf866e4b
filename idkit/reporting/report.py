"""The design-study report: Markdown (and HTML) with figures, certificate, metrics and Monte Carlo fractions.

:func:`write_report` is called by :func:`idkit.pipeline.run_pipeline` with the
results of the four steps; :func:`figures` writes the PNG figures on their
own (the notebooks use it too); :func:`markdown_to_html` is a small converter
for the subset of Markdown the report uses (headings, paragraphs, lists,
tables, images, code), so no extra dependency is needed.
"""
from __future__ import annotations

import html
import math
import re
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ["figures", "write_report", "markdown_to_html", "certificate_lines", "fraction_table"]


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


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(_fmt(c).replace("|", "\\|") for c in r) + " |" for r in rows]
    return lines


def figures(out_dir: str | Path, *, nominal: Any = None, mc_metrics: Mapping[str, Any] | None = None,
            samples: Any = None, summary: Mapping[str, Any] | None = None,
            identification: Mapping[str, Any] | None = None,
            references: Sequence[str] = ()) -> dict[str, Path]:
    """Write the report's PNG figures; returns ``{key: path}``.

    Parameters
    ----------
    out_dir : path
        Folder of the PNG files.
    nominal : SimulationResult, optional
        Nominal closed loop: ``nominal_tracking.png`` (errors and references,
        input) is drawn.
    mc_metrics : dict, optional
        Monte Carlo metrics (:func:`idkit.simulation.runner.simulate_samples` layout):
        ``mc_tracking.png`` (histograms of max |e| after the transient and
        RMSE, with the bounds of ``summary``) and ``mc_constraints.png``.
    samples : Samples, optional
        With ``mc_metrics``: ``mc_gains.png``, the gain (or first two
        parameter) samples marked by whether every bound was met.
    summary : dict, optional
        From :func:`idkit.simulation.montecarlo.summarize` (bounds drawn on the histograms).
    identification : dict, optional
        Identification result: ``identified.png``, relative 95 % intervals.
    references : sequence of str
        Recorded reference signals drawn (dashed) with the first plant state.
    """
    from matplotlib.figure import Figure  # no pyplot: leaves the caller's backend (e.g. a notebook's) alone

    class plt:  # noqa: N801 - the two pyplot calls used below, on bare Figures
        @staticmethod
        def subplots(*args: Any, figsize: Any = None, **kw: Any) -> tuple[Any, Any]:
            fig = Figure(figsize=figsize)
            return fig, fig.subplots(*args, **kw)

        @staticmethod
        def close(fig: Any) -> None:
            return None

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}

    def save(fig: Any, key: str) -> None:
        p = out / f"{key}.png"
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        files[key] = p

    if nominal is not None:
        errs = [n for n in nominal.metrics.get("tracking_rmse", {}) if n in nominal.signals]
        fig, axes = plt.subplots(2 + bool(nominal.input_names), 1, figsize=(7.5, 7), sharex=True)
        ax = axes[0]
        shown = False
        for n in references:
            if n in nominal.signals:
                ax.plot(nominal.time, nominal.signals[n], "k--", lw=1, label=f"{n} (reference)")
                shown = True
        for n in nominal.state_names[:1]:
            ax.plot(nominal.time, nominal.state(n), lw=1.2, label=n)
        ax.set_ylabel("output")
        if shown or nominal.state_names:
            ax.legend(fontsize=8, loc="best")
        for n in errs:
            axes[1].plot(nominal.time, nominal.signals[n], lw=1, label=n)
        axes[1].set_ylabel("tracking error")
        if errs:
            axes[1].legend(fontsize=8, loc="best")
        if nominal.input_names:
            for i, n in enumerate(nominal.input_names):
                axes[2].plot(nominal.time, nominal.inputs[:, i], lw=1, label=n)
            axes[2].set_ylabel("input")
            axes[2].legend(fontsize=8, loc="best")
        axes[-1].set_xlabel("t [s]")
        for a in axes:
            a.grid(True, alpha=0.3)
        fig.suptitle(f"nominal closed loop ({nominal.label})", fontsize=10)
        save(fig, "nominal_tracking")

    if mc_metrics is not None:
        fin = np.asarray(mc_metrics["finite"], dtype=bool)
        names = list(mc_metrics["tracking_rmse"])
        if names:
            fig, axes = plt.subplots(len(names), 2, figsize=(8, 2.8 * len(names)), squeeze=False)
            for i, n in enumerate(names):
                for j, (src, key, lab) in enumerate((("tracking_max_after_transient", "tracking", "max |e| after transient"),
                                                     ("tracking_rmse", "rmse", "RMSE"))):
                    x = np.asarray(mc_metrics[src][n], dtype=float)[fin]
                    x = x[np.isfinite(x)]
                    ax = axes[i, j]
                    if x.size:
                        ax.hist(x, bins=min(40, max(5, x.size // 5)), color="C0", alpha=0.8)
                    b = (summary or {}).get(key, {}).get(n)
                    if b:
                        ax.axvline(b["bound"], color="C3", ls="--", label=f"bound {b['bound']:g}")
                        ax.legend(fontsize=8)
                    ax.set_xlabel(f"{lab} of {n}")
                    ax.set_ylabel("samples")
                    ax.grid(True, alpha=0.3)
            fig.suptitle(f"Monte Carlo: {fin.size} samples ({int(np.sum(~fin))} non-finite)", fontsize=10)
            save(fig, "mc_tracking")
        cons = list(mc_metrics.get("limits", {}))
        bounds = dict((summary or {}).get("state_bounds", {}))
        if cons or bounds:
            items = [(n, np.asarray(mc_metrics["constraint_max"][n], dtype=float), mc_metrics["limits"][n])
                     for n in cons]
            items += [(n, np.asarray(mc_metrics["state_max_abs"][n], dtype=float), b["bound"])
                      for n, b in bounds.items()]
            fig, axes = plt.subplots(1, len(items), figsize=(3.6 * len(items), 3), squeeze=False)
            for ax, (n, x, lim) in zip(axes[0], items):
                x = x[fin & np.isfinite(x)]
                if x.size:
                    ax.hist(x, bins=min(40, max(5, x.size // 5)), color="C2", alpha=0.8)
                ax.axvline(lim, color="C3", ls="--", label=f"limit {lim:g}")
                ax.set_xlabel(f"max |{n}|")
                ax.legend(fontsize=8)
                ax.grid(True, alpha=0.3)
            save(fig, "mc_constraints")
        if samples is not None:
            pairs = list(samples.gains) or list(samples.params)
            if len(pairs) >= 1:
                ok = fin.copy()
                for key, src in (("tracking", "tracking_max_after_transient"), ("rmse", "tracking_rmse")):
                    for n, b in (summary or {}).get(key, {}).items():
                        ok &= np.asarray(mc_metrics[src][n]) <= b["bound"]
                for n in cons:
                    ok &= np.asarray(mc_metrics["constraint_max"][n]) <= mc_metrics["limits"][n]
                for n, b in bounds.items():
                    ok &= np.asarray(mc_metrics["state_max_abs"][n]) <= b["bound"]
                src = samples.gains if samples.gains else samples.params
                xs = np.asarray(src[pairs[0]])
                ys = np.asarray(src[pairs[1]]) if len(pairs) > 1 else np.asarray(mc_metrics["tracking_rmse"][names[0]]) \
                    if names else np.zeros_like(xs)
                fig, ax = plt.subplots(figsize=(5.5, 4.2))
                ax.scatter(xs[ok], ys[ok], s=10, c="C0", label=f"all bounds met ({int(ok.sum())})")
                ax.scatter(xs[~ok], ys[~ok], s=14, c="C3", marker="x", label=f"some bound missed ({int((~ok).sum())})")
                ax.set_xlabel(pairs[0])
                ax.set_ylabel(pairs[1] if len(pairs) > 1 else (f"RMSE of {names[0]}" if names else ""))
                ax.legend(fontsize=8)
                ax.grid(True, alpha=0.3)
                ax.set_title("samples" + (" (gains from the certified box)" if samples.gains else ""), fontsize=10)
                save(fig, "mc_gains")

    if identification is not None:
        free = [(n, e) for n, e in identification["parameters"].items() if not e["fixed"] and e.get("ci95")]
        if free:
            fig, ax = plt.subplots(figsize=(7, 0.45 * len(free) + 1.2))
            for i, (n, e) in enumerate(free):
                v = e["value"]
                lo, hi = e["ci95"]
                ax.errorbar([0.0], [i], xerr=[[100 * (v - lo) / abs(v)], [100 * (hi - v) / abs(v)]], fmt="o",
                            color="C0", capsize=4)
            ax.set_yticks(range(len(free)))
            ax.set_yticklabels([n for n, _ in free])
            ax.set_xlabel("95 % interval relative to the estimate [%]")
            ax.axvline(0, color="k", lw=0.5)
            ax.grid(True, alpha=0.3)
            ax.set_title("identified parameters", fontsize=10)
            save(fig, "identified")
    return files


def certificate_lines(cert: Mapping[str, Any]) -> list[str]:
    """Markdown lines summarising a certificate (verdict, conditions, Riccati, gain box, findings)."""
    lines = [f"**Verdict: {str(cert.get('verdict', '?')).upper()}** (design `{cert.get('design')}`)", ""]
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


def fraction_table(summary: Mapping[str, Any]) -> list[str]:
    """Markdown table of the fraction of Monte Carlo samples meeting each constraint and bound."""
    rows: list[list[Any]] = [["finite run", "-", "-", f"{100 * summary['finite']:.1f} %"]]
    for n, c in summary.get("constraints", {}).items():
        rows.append([f"constraint max {n}", f"<= {c['limit']:g}", c["worst"], f"{100 * c['fraction_met']:.1f} %"])
    for n, c in summary.get("state_bounds", {}).items():
        rows.append([f"max abs {n}", f"<= {c['bound']:g}", c["worst"], f"{100 * c['fraction_met']:.1f} %"])
    for n, c in summary.get("tracking", {}).items():
        rows.append([f"max abs {n} after transient", f"<= {c['bound']:g}", c["worst"],
                     f"{100 * c['fraction_met']:.1f} %"])
    for n, c in summary.get("rmse", {}).items():
        rows.append([f"RMSE of {n}", f"<= {c['bound']:g}", c["worst"], f"{100 * c['fraction_met']:.1f} %"])
    return _table(["requirement", "bound", "worst sample", "samples meeting it"], rows)


def write_report(out_dir: str | Path, *, title: str, identification: Mapping[str, Any],
                 certificate: Mapping[str, Any], run: Any, nominal: Any, montecarlo: Mapping[str, Any],
                 mc_metrics: Mapping[str, Any], samples: Any, description: str = "", pipeline_file: str = "",
                 fmt: str = "both", plots: bool = True, timings: Mapping[str, float] | None = None) -> Path:
    """Write ``report.md`` (and ``report.html`` for ``fmt`` "html"/"both") with its figures into ``out_dir``.

    Parameters
    ----------
    out_dir : path
        Folder of the report and its figures.
    title, description, pipeline_file : str
        Heading, introduction and the pipeline file named in the report.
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

    Returns
    -------
    Path
        The Markdown report (written in every format, the HTML is its rendering).
    """
    out = Path(out_dir)
    summary = montecarlo["summary"]
    figs = figures(out, nominal=nominal, mc_metrics=mc_metrics, samples=samples, summary=summary,
                   identification=identification,
                   references=[n for n, _ in run.controller.reference_names]) if plots else {}
    L: list[str] = [f"# {title}", ""]
    if description:
        L += [description.strip(), ""]
    if pipeline_file:
        L += [f"Pipeline file: `{pipeline_file}`. Reproduce: `idkit run {pipeline_file} --out DIR`.", ""]
    if timings:
        L += ["Wall times: " + ", ".join(f"{k.replace('_s', '')} {v:.1f} s" for k, v in timings.items()), ""]

    # 1. identification
    info = identification.get("info", {})
    L += ["## 1. Identification", "",
          f"Model `{identification.get('model')}` fitted to `{info.get('data')}` ({info.get('samples')} samples, "
          f"hold {info.get('hold')}).", ""]
    rows = []
    for n, e in identification["parameters"].items():
        if e["fixed"]:
            continue
        ci = e.get("ci95") or [None, None]
        rows.append([n, e["value"], e.get("std"), ci[0], ci[1]])
    L += _table(["parameter", "estimate", "std", "95 % low", "95 % high"], rows) + [""]
    fixed = [n for n, e in identification["parameters"].items() if e["fixed"]]
    if fixed:
        pars = identification["parameters"]
        L += ["Fixed: " + ", ".join(f"{n} = {_fmt(pars[n]['value'])}" for n in fixed) + ".", ""]
    fit = identification.get("fit", {})
    if fit.get("rmse"):
        L += ["Fit: " + ", ".join(f"{n} RMSE {_fmt(v)} (NRMSE {_fmt(fit['nrmse_percent'].get(n), 3)} %)"
                                  for n, v in fit["rmse"].items()) + ".", ""]
    sol = identification.get("solver", {})
    ident = identification.get("identifiability", {})
    L += [f"Solver: {sol.get('status')} after {sol.get('iterations')} iterations (success {_fmt(sol.get('success'))}); "
          f"condition number of the scaled sensitivities {_fmt(ident.get('condition_number'))}.", ""]
    if "identified" in figs:
        L += ["![identified parameters](identified.png)", ""]

    # 2. certificate
    L += ["## 2. Certificate (with the identified intervals)", ""] + certificate_lines(certificate) + [""]

    # 3. nominal closed loop
    m = nominal.metrics
    L += ["## 3. Closed loop at the design gains", "",
          f"Run `{run.label}` ({run.controller.name} on {run.plant.name}), {run.t_final:g} s at dt = {run.dt:g} s, "
          f"plant at the identified values.", ""]
    rows = [[n, v, m["tracking_max_after_transient"].get(n)] for n, v in m["tracking_rmse"].items()]
    L += _table(["error", "RMSE", f"max after {m['transient_s']:g} s"], rows) + [""]
    if m["constraints"]:
        L += _table(["constraint", "limit", "max", "violated"],
                    [[c["name"], c["limit"], c["max"], c["violated"]] for c in m["constraints"]]) + [""]
    L += [f"Control energy: {', '.join(f'{k} {_fmt(v)}' for k, v in m['control_energy'].items())}; "
          f"finite: {_fmt(m['finite'])}; integration {m['integration_s']:.2f} s.", ""]
    if "nominal_tracking" in figs:
        L += ["![nominal closed loop](nominal_tracking.png)", ""]

    # 3b. Monte Carlo
    par = montecarlo["parameters"]
    L += ["## 4. Monte Carlo", "",
          f"{montecarlo['n']} samples (seed {montecarlo['seed']}), {montecarlo['t_final']:g} s each, "
          f"{montecarlo['backend']}, {montecarlo['chunks']} chunks, {montecarlo['wall_s']:.1f} s.", "",
          f"- Plant parameters {', '.join(par['names']) or 'none'}: normal around the estimates with "
          + ("the identification's covariance" if par["source"] == "covariance" else
             "independent components from the reported standard deviations (the identification gave no covariance)")
          + (f", truncated to the model bounds ({par['rejected']} draws rejected)" if par.get("rejected") else "")
          + ".",
          "- Gains: " + (", ".join(f"{g} uniform in [{_fmt(lo)}, {_fmt(hi)}]" for g, (lo, hi) in
                                   montecarlo["gain_box"].items()) + " (the certified box)"
                         if montecarlo["gain_box"] else "at the design values (no certified box sampled)") + ".", ""]
    L += fraction_table(summary) + [""]
    pct = summary.get("percentiles", {})
    for src, lab in (("tracking_rmse", "RMSE"), ("tracking_max_after_transient", "max |e| after transient")):
        for n, (p5, p50, p95) in pct.get(src, {}).items():
            L.append(f"- {lab} of {n}: 5 % {_fmt(p5)}, median {_fmt(p50)}, 95 % {_fmt(p95)}")
    L.append("")
    for key, cap in (("mc_tracking", "Monte Carlo tracking"), ("mc_constraints", "Monte Carlo constraints"),
                     ("mc_gains", "samples")):
        if key in figs:
            L += [f"![{cap}]({key}.png)", ""]
    L += ["## Files", "",
          "`identification.json`, `certificate.json` (re-check: `idkit verify certificate.json`), "
          "`nominal_metrics.json`, `nominal_trajectory.csv`, `montecarlo.json`, `montecarlo_samples.csv` "
          "(one row per sample: drawn values and metrics).", ""]
    text = "\n".join(L)
    md = out / "report.md"
    md.write_text(text)
    if fmt in ("html", "both"):
        (out / "report.html").write_text(markdown_to_html(text, title=title))
    return md


def _inline(s: str) -> str:
    s = html.escape(s, quote=False)
    s = re.sub(r"`([^`]+)`", r"<code>\1</code>", s)
    s = re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", s)
    return s


def markdown_to_html(text: str, title: str = "report") -> str:
    """Render the Markdown subset of the report (headings, lists, tables, images, paragraphs) as HTML."""
    out = ["<!DOCTYPE html>", "<html><head><meta charset='utf-8'>", f"<title>{html.escape(title)}</title>",
           "<style>body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em}"
           "table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:2px 8px}"
           "img{max-width:100%}code{background:#f3f3f3}</style></head><body>"]
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        ln = lines[i]
        if not ln.strip():
            i += 1
            continue
        m = re.match(r"^(#{1,6}) (.*)$", ln)
        if m:
            k = len(m.group(1))
            out.append(f"<h{k}>{_inline(m.group(2))}</h{k}>")
            i += 1
            continue
        m = re.match(r"^!\[([^\]]*)\]\(([^)]+)\)$", ln.strip())
        if m:
            out.append(f"<p><img alt='{html.escape(m.group(1))}' src='{html.escape(m.group(2))}'></p>")
            i += 1
            continue
        if ln.startswith("|"):
            rows = []
            while i < len(lines) and lines[i].startswith("|"):
                cells = re.split(r"(?<!\\)\|", lines[i].strip()[1:-1])
                rows.append([c.strip().replace("\\|", "|") for c in cells])
                i += 1
            out.append("<table>")
            out.append("<tr>" + "".join(f"<th>{_inline(c)}</th>" for c in rows[0]) + "</tr>")
            for r in rows[2:]:
                out.append("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>")
            out.append("</table>")
            continue
        if ln.startswith("- "):
            out.append("<ul>")
            while i < len(lines) and lines[i].startswith("- "):
                out.append(f"<li>{_inline(lines[i][2:])}</li>")
                i += 1
            out.append("</ul>")
            continue
        para = []
        while i < len(lines) and lines[i].strip() and not re.match(r"^(#|\||- |!\[)", lines[i]):
            para.append(lines[i])
            i += 1
        out.append(f"<p>{_inline(' '.join(para))}</p>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"
