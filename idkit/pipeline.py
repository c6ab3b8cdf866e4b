"""The identify -> certify -> simulate -> report pipeline.

A pipeline file (TOML, validated against :class:`Pipeline`; unknown keys are
errors) names

* ``[identify]``: the plant model, the CSV log, free/fixed parameters, start
  values, the input hold, the initial states (``x0 = {STATE = value}``,
  ``fix_x0``/``free_x0`` lists of states, ``fit_x0``);
* ``[design]``: the design file whose conditions are certified with the
  identified 95 % intervals and whose closed loop is simulated, the run label,
  and which design tables receive the identified values (e.g. the plant's
  true parameters and the controller's initial estimates);
* ``[simulate]``: the horizon of the nominal closed loop;
* ``[montecarlo]``: number of samples, seed, horizon, which uncertainty is
  sampled (parameters from the identified covariance, gains uniformly from
  the certified box), tracking bounds;
* ``[report]``: title and format.

:func:`run_pipeline` runs the four steps and writes into ``out``:
``identification.json``, ``certificate.json``, ``nominal_metrics.json``,
``nominal_trajectory.csv``, ``montecarlo.json``, ``montecarlo_samples.csv``,
PNG figures and ``report.md`` (and ``report.html``).  Paths inside the
pipeline file are relative to the file.  Outputs are written into a temporary
folder next to ``out`` and moved in at the end, so a failed run leaves no
half-written report.

Before the first step runs, every stage is checked: the pipeline and design
files, the output folder (refused when it exists and is not empty, unless
``force``), the log (read and validated once, so a bad cell in its last row is
reported before any fitting), fixed and start values that contradict each
other, and the memory of the nominal run and of the Monte Carlo against the
budget (:mod:`idkit.simulation.budget`).
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Literal, Mapping


from idkit.errors import DataError, DesignError
from idkit.design import bounded, count, seed
from idkit.jsonio import check_output_dir, staged_directory, write_json_atomic
from idkit.reporting.units import add_parameter_units, metric_units

__all__ = ["Identify", "DesignRef", "Simulate", "MonteCarlo", "Report", "Pipeline", "PipelineResult",
           "load_pipeline", "run_pipeline", "intervals_from_result"]


@dataclass(frozen=True)
class Identify:
    """Step 1: grey-box identification from a CSV log (see :func:`idkit.identification.estimator.identify`)."""

    model: str
    data: str
    options: dict[str, Any] = field(default_factory=dict)
    map: dict[str, str] = field(default_factory=dict)
    free: tuple[str, ...] = ()
    fixed: dict[str, float] = field(default_factory=dict)
    start: dict[str, float] = field(default_factory=dict)
    hold: str | None = field(default=None, metadata={"check": lambda v: None if v in (None, "zoh", "foh",
                                                                                        "bandlimited")
                                                     else "must be 'zoh', 'foh' or 'bandlimited'"})
    time_column: str = "t"
    fit_x0: bool = True
    x0: dict[str, float] = field(default_factory=dict)
    fix_x0: tuple[str, ...] = ()
    free_x0: tuple[str, ...] = ()
    max_iter: int = count(100, 1, 10**6)
    allow_unidentifiable: bool = False


@dataclass(frozen=True)
class DesignRef:
    """The design file certified and simulated (path relative to the pipeline file)."""

    file: str
    run: str | None = None
    overrides: tuple[str, ...] = ()
    identified_into: tuple[str, ...] = ()


@dataclass(frozen=True)
class Simulate:
    """Step 3a: the nominal closed loop at the design's (certified) gains."""

    t_final: float | None = bounded(None, 0.0, 1e9, lo_open=True)


@dataclass(frozen=True)
class MonteCarlo:
    """Step 3b: Monte Carlo over identified parameters and certified gains."""

    samples: int = count(100, 1, 10**8)
    seed: int = seed(0)
    t_final: float | None = bounded(None, 0.0, 1e9, lo_open=True)
    parameters: tuple[str, ...] | None = None
    sample_gains: bool = True
    truncate_to_bounds: bool = True
    chunk_size: int = count(0, 0, 10**8)
    threads: int = count(2, 1, 1024)
    processes: int = count(1, 1, 1024)
    tracking_bounds: dict[str, float] = field(default_factory=dict)
    rmse_bounds: dict[str, float] = field(default_factory=dict)
    state_bounds: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Report:
    """Step 4: the report."""

    title: str = "idkit design study"
    format: Literal["markdown", "html", "both"] = "both"
    plots: bool = True


@dataclass(frozen=True)
class Pipeline:
    """Schema of a pipeline file."""

    identify: Identify
    design: DesignRef
    simulate: Simulate = field(default_factory=Simulate)
    montecarlo: MonteCarlo = field(default_factory=MonteCarlo)
    report: Report = field(default_factory=Report)
    description: str = ""


def load_pipeline(path: str | Path, overrides: tuple[str, ...] | list[str] = ()) -> Pipeline:
    """Read and validate a pipeline file.

    Raises
    ------
    DesignError
        Missing file, bad TOML, unknown key, wrong type, missing value.
    """
    from idkit.design import apply_overrides, parse_design, read_toml

    data = apply_overrides(read_toml(path), list(overrides), file=str(path))
    return parse_design(data, Pipeline, file=str(path))


def intervals_from_result(result: Mapping[str, Any], *, file: str | None = None) -> dict[str, tuple[float, float]]:
    """The 95 % intervals of the free parameters of an identification result."""
    out: dict[str, tuple[float, float]] = {}
    for name, e in result.get("parameters", {}).items():
        if e.get("fixed") or e.get("ci95") is None:
            continue
        lo, hi = (float(v) for v in e["ci95"])
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise DataError(f"bad 95 % interval [{lo}, {hi}]", file=file, key=name)
        out[name] = (lo, hi)
    return out


@dataclass
class PipelineResult:
    """What :func:`run_pipeline` produced.

    Attributes
    ----------
    out : Path
        Output folder.
    report : Path
        The Markdown report (``report.html`` next to it when asked for).
    identification, certificate, nominal, montecarlo : dict
        The step results (as written to the JSON files).
    timings : dict
        Wall time of each step [s].
    """

    out: Path
    report: Path
    identification: dict[str, Any]
    certificate: dict[str, Any]
    nominal: dict[str, Any]
    montecarlo: dict[str, Any]
    timings: dict[str, float]

    @property
    def identified(self) -> Any:
        """The identification as an :class:`~idkit.results.IdentificationReport` (``.to_pandas()``, ``.plot()``)."""
        from idkit.results import report_from_json

        return report_from_json(self.identification, str(self.out / "identification.json"))

    @property
    def cert(self) -> Any:
        """The certificate as a :class:`~idkit.api.Certificate` (``.conditions_table()``, ``.box_table()``, ``.plot()``)."""
        from idkit.api import Certificate

        return Certificate(self.certificate, str(self.out / "certificate.json"))

    def summary(self) -> str:
        """Where the report is, the certificate's verdict, the Monte Carlo pass rate and each step's time."""
        mc = self.montecarlo or {}
        lines = [f"pipeline in {self.out}: report {self.report.name}",
                 f"  identification: {self.identified.rejection or 'accepted'}",
                 f"  certificate: {self.certificate.get('verdict')}"]
        summ = mc.get("summary") or {}
        if mc.get("n") is not None:
            lines.append(f"  monte carlo: {mc['n']} samples, finite {100 * float(summ.get('finite', 0.0)):.1f} %"
                         + "".join(f"; {k} <= {v['limit']:g} met {100 * v['fraction_met']:.1f} %"
                                   for k, v in (summ.get("constraints") or {}).items()))
        lines.append("  time: " + ", ".join(f"{k} {v:.2f} s" for k, v in self.timings.items()))
        return "\n".join(lines)

    def to_pandas(self) -> Any:
        """One row per step: what it concluded and its wall time [s]."""
        import pandas as pd

        mc = (self.montecarlo or {}).get("summary") or {}
        nm = self.nominal or {}
        rows = [("identify", self.identified.rejection or "accepted"),
                ("certify", str(self.certificate.get("verdict"))),
                ("simulate", "finite" if nm.get("finite", True) else f"diverged at {nm.get('diverged_at_s')} s"),
                ("montecarlo", f"finite {100 * float(mc.get('finite', 0.0)):.1f} %" if mc else "not run")]
        return pd.DataFrame([{"step": s, "outcome": o, "wall_s": self.timings.get(f"{s}_s")} for s, o in rows]
                            ).set_index("step")

    def plot(self) -> Any:
        """The identified parameters with their 95 % intervals (the report's other figures are files in ``out``)."""
        return self.identified.plot()

    def __repr__(self) -> str:
        from idkit.reporting.display import short_repr

        return short_repr("PipelineResult", [str(self.out), f"certificate {self.certificate.get('verdict')}"])

    def _repr_html_(self) -> str:
        """The summary and the identified parameters, for Jupyter."""
        from idkit.reporting.display import result_html

        return result_html(f"PipelineResult: {self.out.name}", self.summary(), self.identified.to_pandas(),
                           f"report: {self.report}")


def _resolve(base: Path, p: str) -> str:
    q = Path(p)
    return str(q if q.is_absolute() else (base / q))


def _set_dotted(data: dict[str, Any], dotted: str, values: Mapping[str, float], file: str) -> None:
    node = data
    for part in dotted.split("."):
        nxt = node.setdefault(part, {})
        if not isinstance(nxt, dict):
            raise DesignError("identified_into names a key that is not a table", file=file,
                              key=f"design.identified_into ({dotted})")
        node = nxt
    node.update({k: float(v) for k, v in values.items()})


def _check_identify(cfg: Identify, base: Path, file: str, lg: Any) -> None:
    """Before any step runs: the model builds, the named parameters exist, the log has the model's signals."""
    from idkit.identification.estimator import make_dataset
    from idkit.models import resolve_model

    try:
        model = resolve_model(cfg.model, dict(cfg.options), base=base)
    except TypeError as exc:
        raise DesignError(f"bad model options: {exc}", file=file, key="identify.options") from None
    names = set(model.parameters.names)
    for key, given in (("identify.free", cfg.free), ("identify.fixed", cfg.fixed), ("identify.start", cfg.start)):
        unknown = [n for n in given if n not in names]
        if unknown:
            raise DesignError(f"{unknown[0]!r} is not a parameter of {model.name} (its parameters: "
                              f"{', '.join(model.parameters.names)})", file=file, key=key)
    make_dataset(model, lg, dict(cfg.map) or None, cfg.hold)  # missing columns, bad map, hold


def _check_processes(processes: int, file: str) -> None:
    """Refuse more Monte Carlo worker processes than this machine has cores (1000 were started as asked)."""
    import os

    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    if processes > cores:
        raise DesignError(f"{processes} worker processes on a machine with {cores} usable cores (at most {cores}; "
                          "use threads for more parallel samples)", file=file, key="montecarlo.processes")


def _step_identify(cfg: Identify, base: Path, log: Callable[[str], None], lg: Any = None) -> dict[str, Any]:
    from idkit.identification.logs import read_log
    from idkit.identification.estimator import identify, make_dataset
    from idkit.models import resolve_model

    try:
        model = resolve_model(cfg.model, dict(cfg.options), base=base)  # a plant file is relative to the pipeline
    except TypeError as exc:
        raise DesignError(f"bad model options: {exc}", key="identify.options") from None
    path = _resolve(base, cfg.data)
    lg = read_log(path, time_column=cfg.time_column) if lg is None else lg
    data = make_dataset(model, lg, dict(cfg.map) or None, cfg.hold)
    log(f"[1/5] identify {model.name} on {cfg.data}: {lg.n} samples, hold {data.hold}, "
        f"free {list(cfg.free) or 'all not fixed'}")
    res = identify(model, data, free=list(cfg.free) or None, fixed=dict(cfg.fixed), start=dict(cfg.start),
                   fit_x0=cfg.fit_x0, x0=dict(cfg.x0) or None, fix_x0=tuple(cfg.fix_x0), free_x0=tuple(cfg.free_x0),
                   max_iter=cfg.max_iter, allow_unidentifiable=cfg.allow_unidentifiable)
    from idkit.errors import FitRejectedError

    try:  # a rejected fit never feeds certification or simulation (exit 5, nothing written)
        res.raise_if_rejected()
    except FitRejectedError as exc:
        raise FitRejectedError(f"{cfg.data}: identification rejected, the pipeline stops before certify: "
                               + "; ".join(exc.reasons), exc.reasons) from None
    doc = res.to_json()
    doc.setdefault("info", {})["data"] = cfg.data
    add_parameter_units(doc, model)  # as idkit identify writes it
    bounds = {p.name: (float(p.lower), float(p.upper)) for p in model.parameters}
    doc["bounds"] = {k: list(v) for k, v in bounds.items() if k in res.free}
    return doc


def run_pipeline(path: str | Path, out: str | Path, *, scheduler: str | None = None, samples: int | None = None,
                 overrides: tuple[str, ...] | list[str] = (), progress: bool = True,
                 log: Callable[[str], None] | None = None, force: bool = False,
                 max_memory: int | None = None) -> PipelineResult:
    """Run a pipeline file: identify, certify, simulate (nominal and Monte Carlo), report.

    Parameters
    ----------
    path : str or Path
        Pipeline file (TOML).
    out : str or Path
        Output folder, built beside its place and renamed into it (an existing
        non-empty folder is refused unless ``force``, which replaces it whole).
    scheduler : str, optional
        Dask scheduler address for the Monte Carlo (``"local"``: start a
        LocalCluster; None: run in this process).
    samples : int, optional
        Override of ``montecarlo.samples``.
    overrides : sequence of str
        ``table.key=value`` overrides of the pipeline file.
    progress : bool
        Progress bar of the Monte Carlo on stderr.
    log : callable, optional
        Receives one line per step (default: print to stderr).
    force : bool
        Replace an existing non-empty ``out``.
    max_memory : int, optional
        Memory budget [bytes] of the nominal run and the Monte Carlo (default half the RAM).

    Raises
    ------
    DesignError, DataError
        Bad pipeline, design or log (nothing is written).
    """
    from idkit.certification.certify import certify
    from idkit.simulation.montecarlo import RunSpec, draw_samples, parameter_distribution, run_dask, run_local, summarize
    from idkit.simulation.montecarlo import scenario_data
    from idkit.simulation.montecarlo import write_samples_csv
    from idkit.reporting.report import write_report
    from idkit.simulation.runner import simulate_run

    def _log(msg: str) -> None:
        (log or (lambda m: print(m, file=sys.stderr, flush=True)))(msg)

    path = Path(path)
    cfg = load_pipeline(path, overrides)
    if samples is not None:
        if not 1 <= samples <= 10**8:
            raise DesignError(f"--samples {samples}: must be in [1, 1e8]", key="montecarlo.samples")
        cfg = replace(cfg, montecarlo=replace(cfg.montecarlo, samples=int(samples)))
    base = path.resolve().parent
    out = Path(out)
    timings: dict[str, float] = {}
    # before any work; the folder must neither be nor hold the pipeline, its design or its log (issue 12)
    inputs = [path, _resolve(base, cfg.design.file), _resolve(base, cfg.identify.data)]
    check_output_dir(out, force=force, inputs=inputs)

    # validate the design before the (long) identification
    from idkit.design import apply_overrides, parse_design, read_toml
    from idkit.scenario import load_scenario, resolve_design_paths

    design_file = _resolve(base, cfg.design.file)
    design_data = apply_overrides(read_toml(design_file), list(cfg.design.overrides), file=design_file)
    if isinstance(design_data.get("scenario"), str):  # relative paths inside the design: against the design file
        design_data = resolve_design_paths(design_data, design_file)
    name = design_data.get("scenario")
    if not isinstance(name, str):
        raise DesignError("missing value", file=design_file, key="scenario")
    mod = load_scenario(name, file=design_file)
    parse_design(scenario_data(design_data, mod), mod.Design, file=design_file)
    # and every file the pipeline or its design names (a plant file, a CSV reference, a result file)
    from idkit.userfiles import referenced_files

    inputs += referenced_files(read_toml(path), base) + referenced_files(design_data, Path(design_file).parent)
    check_output_dir(out, force=force, inputs=inputs)
    if not hasattr(mod, "certification"):
        raise DesignError(f"scenario {name!r} has no certification conditions", file=str(path), key="design.file")

    # every stage checked before the first runs: the log, contradicting values, the sizes
    from idkit.identification.logs import read_log
    from idkit.simulation.budget import check_budget, estimate_run

    log_data = read_log(_resolve(base, cfg.identify.data), time_column=cfg.identify.time_column)
    _check_identify(cfg.identify, base, str(path), log_data)
    both = sorted(set(cfg.identify.fixed) & set(cfg.identify.start))
    if both:
        raise DesignError(f"{both[0]!r} is both fixed and given a start value", file=str(path), key="identify.start")
    _mc = cfg.montecarlo
    _nom = RunSpec(design_data=design_data, label=cfg.design.run, t_final=cfg.simulate.t_final, file=design_file)
    check_budget(estimate_run(_nom.build()), max_memory, what="the nominal run")
    _mcs = RunSpec(design_data=design_data, label=cfg.design.run, file=design_file,
                   t_final=_mc.t_final if _mc.t_final is not None else cfg.simulate.t_final)
    _check_processes(_mc.processes, str(path))
    _chunk = (_mc.chunk_size or math.ceil(_mc.samples / max(10, 4 * _mc.processes))) * _mc.processes
    check_budget(estimate_run(_mcs.build(), samples=_mc.samples, chunk=_chunk, record=False,
                              processes=_mc.processes), max_memory,
                 what=f"the Monte Carlo ({_mc.samples} samples, {_mc.processes} processes)")

    # 1. identify
    t0 = time.perf_counter()
    ident = _step_identify(cfg.identify, base, _log, log_data)
    timings["identify_s"] = time.perf_counter() - t0
    intervals = intervals_from_result(ident)
    values = {k: v["value"] for k, v in ident["parameters"].items() if not v["fixed"]}
    _log("      " + ", ".join(f"{k} = {values[k]:.4g} [{lo:.4g}, {hi:.4g}]" for k, (lo, hi) in intervals.items()))

    # 2. certify with the identified intervals
    t0 = time.perf_counter()
    for dotted in cfg.design.identified_into:
        _set_dotted(design_data, dotted, values, str(path))
    design = parse_design(scenario_data(design_data, mod), mod.Design, file=design_file)
    from idkit.certification.verify import effective_identified  # only ranges that change the problem are embedded

    problem = mod.certification(design, identified=effective_identified(mod, design, intervals))
    from idkit.certification.fromdesign import with_file_deviations  # overrides, identified values: as certify --set

    problem = with_file_deviations(problem, design_file, overrides=cfg.design.overrides)
    cert = certify(problem)
    timings["certify_s"] = time.perf_counter() - t0
    box = cert.get("gain_set", {}).get("box") or {}
    _log(f"[2/5] certify {cfg.design.file}: {cert['verdict']}"
         + (f"; gain box {', '.join(f'{g} in [{lo:.4g}, {hi:.4g}]' for g, (lo, hi) in box.items())}" if box
            else "; no certified gain box"))

    # 3a. nominal closed loop
    t0 = time.perf_counter()
    spec = RunSpec(design_data=design_data, label=cfg.design.run, t_final=cfg.simulate.t_final, file=design_file)
    run = spec.build()
    nominal = simulate_run(run)
    timings["simulate_s"] = time.perf_counter() - t0
    nm = nominal.metrics
    _log(f"[3/5] simulate {run.label}: {run.t_final:g} s at dt {run.dt:g}: "
         + ", ".join(f"{k} rmse {v:.3g}" for k, v in nm["tracking_rmse"].items())
         + f"; violated: {[c['name'] for c in nm['constraints'] if c['violated']] or 'none'}")

    # 3b. Monte Carlo
    mc_cfg = cfg.montecarlo
    t0 = time.perf_counter()
    plant_names = set(run.plant.parameters.names)
    wanted = mc_cfg.parameters if mc_cfg.parameters is not None else tuple(
        n for n in intervals if n in plant_names)
    missing = [n for n in wanted if n not in plant_names]
    if missing:
        raise DesignError(f"{missing[0]!r} is not a parameter of the plant {run.plant.name}",
                          file=str(path), key="montecarlo.parameters")
    dist = parameter_distribution(ident, wanted, bounds={k: tuple(v) for k, v in ident.get("bounds", {}).items()}
                                  if mc_cfg.truncate_to_bounds else None)
    dist = replace(dist, fixed={})  # fixed parameters stay at the design's values
    gain_box = {k: v for k, v in box.items() if k in run.controller.gains} if mc_cfg.sample_gains else {}
    smp = draw_samples(mc_cfg.samples, mc_cfg.seed, dist, gain_box)
    mc_spec = RunSpec(design_data=design_data, label=cfg.design.run,
                      t_final=mc_cfg.t_final if mc_cfg.t_final is not None else cfg.simulate.t_final,
                      file=design_file)
    _log(f"[4/5] monte carlo: {smp.n} samples (seed {mc_cfg.seed}) of {list(dist.names)} "
         f"(normal, {dist.source}) and {list(gain_box) or 'no gains'} (uniform in the certified box)"
         + (f" on dask {scheduler}" if scheduler else " locally"))
    chunk = mc_cfg.chunk_size or None
    if scheduler:
        mc = run_dask(mc_spec, smp, scheduler=None if scheduler == "local" else scheduler, chunk_size=chunk,
                      progress=progress)
    else:
        mc = run_local(mc_spec, smp, chunk_size=chunk, progress=progress, threads=mc_cfg.threads,
                       processes=mc_cfg.processes)
    timings["montecarlo_s"] = time.perf_counter() - t0
    summary = summarize(mc, tracking_bounds=mc_cfg.tracking_bounds, rmse_bounds=mc_cfg.rmse_bounds,
                        state_bounds=mc_cfg.state_bounds)
    mc_doc = {"n": smp.n, "seed": mc_cfg.seed, "backend": mc.backend, "chunks": mc.chunks, "wall_s": mc.wall_s,
              "t_final": mc_spec.t_final if mc_spec.t_final is not None else run.t_final,
              "parameters": {"names": list(dist.names), "mean": dist.mean, "cov": dist.cov, "source": dist.source,
                             "rejected": smp.rejected},
              "gain_box": gain_box, "summary": summary}
    _log(f"      {smp.n} runs in {mc.wall_s:.1f} s; finite {summary['finite']:.1%}"
         + "".join(f"; {k} <= {v['limit']:g} met {v['fraction_met']:.1%}" for k, v in summary["constraints"].items())
         + "".join(f"; |{k}| <= {v['bound']:g} met {v['fraction_met']:.1%}" for k, v in summary["state_bounds"].items())
         + "".join(f"; |{k}| <= {v['bound']:g} met {v['fraction_met']:.1%}" for k, v in summary["tracking"].items()))

    # 4. report (everything goes to a temp folder first)
    t0 = time.perf_counter()
    with staged_directory(out, ".idkit-run-", force=force, inputs=inputs) as tmp:
        write_json_atomic(tmp / "identification.json", ident)
        write_json_atomic(tmp / "certificate.json", cert)
        write_json_atomic(tmp / "nominal_metrics.json", {**nm, "units": metric_units(run, nm)})
        write_json_atomic(tmp / "montecarlo.json", mc_doc)
        nominal.to_csv(tmp / "nominal_trajectory.csv")
        m = mc.metrics
        write_samples_csv(tmp / "montecarlo_samples.csv", smp, m)  # the table of `idkit montecarlo`
        report = write_report(tmp, title=cfg.report.title, description=cfg.description, pipeline_file=str(path),
                              identification=ident, certificate=cert, run=run, nominal=nominal, montecarlo=mc_doc,
                              mc_metrics=m, samples=smp, fmt=cfg.report.format, plots=cfg.report.plots,
                              timings=timings)
    timings["report_s"] = time.perf_counter() - t0
    _log("[5/5] report written")
    return PipelineResult(out, out / report.name, ident, cert, nm, mc_doc, timings)
