"""The Python API behind ``import idkit``: the command-line steps as functions returning typed objects.

>>> import idkit
>>> res = idkit.identify("plant.py", "log.csv", free=["J", "b"])       # doctest: +SKIP
>>> print(res.summary())                                               # doctest: +SKIP
>>> cert = idkit.certify("design.toml", params="result.json")          # doctest: +SKIP
>>> sims = idkit.simulate("design.toml", params="result.json")         # doctest: +SKIP

A model is a built-in name, an installed plug-in's name, a plant file
``path/to/plant.py[:factory]`` or a :class:`~idkit.model.Model`; a result is a
path to ``result.json`` or an :class:`~idkit.results.IdentificationReport`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from idkit.errors import DataError
from idkit.identified import apply_result, design_sets, identified_runs, parameter_corner_runs
from idkit.results import IdentificationReport, load_result, report_from_json

__all__ = ["identify", "predict", "certify", "verify", "simulate", "Prediction", "Certificate", "Simulations", "as_model",
           "apply_result", "parameter_corner_runs", "design_sets", "identified_runs", "tune", "design_experiment"]


def as_model(model: Any, options: Mapping[str, Any] | None = None) -> Any:
    """A :class:`~idkit.model.Model` from a name, a plant-file path or a Model (returned as is)."""
    from idkit.model import Model
    from idkit.models import resolve_model

    if isinstance(model, Model):
        return model
    return resolve_model(str(model), dict(options or {}))


def _signal_to_column(mapping: Mapping[str, str] | None) -> dict[str, str] | None:
    """The API's ``{column: signal}`` (as ``--map COLUMN=signal``) as make_dataset's ``{signal: column}``."""
    if not mapping:
        return None
    out: dict[str, str] = {}
    for col, sig in mapping.items():
        if sig in out:
            raise DataError(f"map: signal {sig!r} mapped twice (from columns {out[sig]!r} and {col!r})")
        out[str(sig)] = str(col)
    return out


def _as_report(result: Any, model: Any = None) -> IdentificationReport:
    rep = result if isinstance(result, IdentificationReport) else load_result(result)
    if model is not None:
        rep.check_model(model)
        rep = rep.with_units(model)
    return rep


def identify(model: Any, data: Any, *, options: Mapping[str, Any] | None = None,
             map: Mapping[str, str] | None = None, free: Sequence[str] | None = None,
             fixed: Mapping[str, float] | None = None, start: Mapping[str, float] | None = None,
             hold: str | None = None, time_column: str = "t", fit_x0: bool = True, max_iter: int = 100,
             allow_unidentifiable: bool = False, out: str | Path | None = None) -> IdentificationReport:
    """Grey-box identification from a CSV log (``idkit identify``), like MATLAB's ``nlgreyest``.

    Parameters
    ----------
    model : str or Model
        Built-in name, plug-in name, plant file ``path/to/plant.py[:factory]``, or a Model.
    data : str, Log, DataFrame, mapping or ndarray
        The CSV log (path), a log read by :func:`idkit.identification.logs.read_log`, or a table
        (:func:`idkit.identification.frames.as_log`: the time column ``time_column`` or the index;
        an array in the order time, inputs, outputs); missing output samples (nan) are masked.
    options : mapping, optional
        Build options of the model factory.
    map : mapping, optional
        ``{column: signal}`` when the columns are not named after the model's inputs and outputs.
    free, fixed, start : optional
        Parameters to fit (default: every one not fixed), values to hold, start values.
    hold : {"zoh", "foh", "bandlimited"}, optional
        Inter-sample behaviour of the inputs (default: chosen from the data).
    time_column : str
        Name of the time column.
    fit_x0 : bool
        Fit the initial state as well.
    max_iter : int
        Levenberg-Marquardt iterations.
    allow_unidentifiable : bool
        Fit even when the identifiability check fails.
    out : path, optional
        Also write ``result.json`` there (atomically).

    Returns
    -------
    IdentificationReport
        Estimates with standard deviations and 95 % intervals (``.summary()``, ``.to_pandas()``, ``.plot()``).

    Raises
    ------
    UnidentifiableError
        The free parameters cannot be identified from the logged signals.
    DataError, DesignError
        Bad log, mapping or model.
    """
    from idkit.identification.estimator import identify as _identify
    from idkit.identification.estimator import make_dataset
    from idkit.identification.logs import read_log
    from idkit.identification.frames import as_log

    m = as_model(model, options)
    log = read_log(data, time_column=time_column) if isinstance(data, (str, Path)) else as_log(
        data, time_column=time_column, model=m, name=f"<{type(data).__name__}>")
    ds = make_dataset(m, log, _signal_to_column(map), hold)
    res = _identify(m, ds, free=list(free) if free else None, fixed=dict(fixed or {}), start=dict(start or {}),
                    fit_x0=fit_x0, max_iter=max_iter, allow_unidentifiable=allow_unidentifiable)
    doc = res.to_json()
    doc.setdefault("info", {})["options"] = dict(options or {})
    from idkit.reporting.units import add_parameter_units

    add_parameter_units(doc, m)  # as idkit identify writes it
    if out is not None:
        from idkit.jsonio import write_json_atomic

        write_json_atomic(out, doc, indent=2)
    return report_from_json(doc, str(out) if out is not None else None).with_units(m)


@dataclass(frozen=True)
class Prediction:
    """A simulation of identified parameters on a log (``idkit predict``), like MATLAB's ``compare``.

    Attributes
    ----------
    time : ndarray
        Sample times.
    measured, predicted : dict
        ``{output: ndarray}`` for the measured outputs.
    rmse, nrmse_percent : dict
        Fit per output.
    x0 : ndarray
        Initial state used.
    units : dict
        ``{output: unit}`` as the model declares them (axis labels of :meth:`plot`).
    """

    time: np.ndarray
    measured: dict[str, np.ndarray]
    predicted: dict[str, np.ndarray]
    rmse: dict[str, float]
    nrmse_percent: dict[str, float]
    x0: np.ndarray = field(default_factory=lambda: np.zeros(0))
    units: dict[str, str] = field(default_factory=dict)

    def __repr__(self) -> str:
        from idkit.reporting.display import short_repr

        t_end = float(self.time[-1]) if len(self.time) else 0.0
        return short_repr("Prediction", [f"{len(self.time)} samples over {t_end:g} s"] +
                          [f"{n} NRMSE {v:.3g} %" for n, v in self.nrmse_percent.items()])

    def _repr_html_(self) -> str:
        """The summary and the first rows of measured and predicted outputs, for Jupyter."""
        from idkit.reporting.display import result_html

        return result_html("Prediction", self.summary(), self.to_pandas(), "figure: .plot(), .plot_residuals()")

    def summary(self) -> str:
        """One line per output: RMSE and NRMSE."""
        return "\n".join(f"predict {n}: RMSE {v:.4g}, NRMSE {self.nrmse_percent[n]:.3g} %" for n, v in self.rmse.items())

    def to_pandas(self) -> Any:
        """Time-indexed DataFrame of measured and predicted outputs."""
        import pandas as pd

        cols: dict[str, np.ndarray] = {}
        for n in self.measured:
            cols[f"{n}_measured"] = self.measured[n]
            cols[f"{n}_predicted"] = self.predicted[n]
        return pd.DataFrame(cols, index=pd.Index(self.time, name="t"))

    def plot(self, noise_std: Mapping[str, float] | None = None, errors: bool = True, title: str = "") -> Any:
        """Measured against predicted per output, with units, each error on an axis of its own; returns the Figure.

        Parameters
        ----------
        noise_std : mapping, optional
            Noise standard deviation per output (e.g. ``result.info["noise_std"]``), named in the legend.
        errors : bool
            Draw the error (measured - predicted) below each output.
        title : str
            Figure title.
        """
        from idkit.reporting.study_plots import plot_fit

        return plot_fit(self.time, self.measured, self.predicted, units=self.units, noise_std=noise_std,
                        nrmse=self.nrmse_percent, errors=errors,
                        title=title or "Prediction: measured outputs and the model simulated with the estimates")

    def plot_residuals(self, analysis: Mapping[str, Any] | None = None) -> Any:
        """The errors over time and their autocorrelation with the 99 % band of white noise; returns the Figure.

        Parameters
        ----------
        analysis : mapping, optional
            ``{output: analysis}`` of ``result.json`` (``residuals.datasets[i].outputs``) to draw its
            whiteness test; without it the autocorrelation is computed from these errors.
        """
        from idkit.reporting.study_plots import plot_residuals

        return plot_residuals(self.time, self.measured, self.predicted, units=self.units, analysis=analysis)


def predict(model: Any, result: Any, data: Any, *, options: Mapping[str, Any] | None = None,
            map: Mapping[str, str] | None = None, hold: str | None = None, time_column: str = "t",
            fit_x0: bool = True) -> Prediction:
    """Simulate identified parameters on a (validation) log.

    Parameters
    ----------
    model : str or Model
        The model the result is for.
    result : str or IdentificationReport
        ``result.json`` or a loaded result (refused when it is for another model).
    data : str, Log, DataFrame, mapping or ndarray
        The log (as for :func:`identify`).
    options : mapping, optional
        Build options of the model factory (default: those recorded in the result).
    map : mapping, optional
        ``{column: signal}``.
    hold : str, optional
        Input hold.
    time_column : str
        Time column.
    fit_x0 : bool
        Fit the initial state to the log (default) or start at the model's initial state.
    """
    from idkit.identification.estimator import fit_initial_state, make_dataset
    from idkit.identification.logs import read_log
    from idkit.identification.frames import as_log
    from idkit.identification.discretization import prediction_substeps
    from idkit.identification.openloop import OpenLoop

    rep0 = result if isinstance(result, IdentificationReport) else load_result(result)
    opts = options if options is not None else dict(rep0.info.get("options") or {})
    m = as_model(model, opts)
    rep = _as_report(rep0, m)
    p = m.parameters.vector(rep.values)
    log = read_log(data, time_column=time_column) if isinstance(data, (str, Path)) else as_log(
        data, time_column=time_column, model=m, name=f"<{type(data).__name__}>")
    ds = make_dataset(m, log, _signal_to_column(map), hold)
    ns = prediction_substeps(m, ds, p, rep0.info)
    x0 = fit_initial_state(m, ds, p, substeps=ns) if fit_x0 else m.x0
    ol = OpenLoop(m, ds.time, ds.inputs, ds.hold, ns)
    Y = ol.outputs(p, x0)
    meas, pred, rmse, nrmse = {}, {}, {}, {}
    for j, n in enumerate(m.output_names):
        if n in ds.outputs:
            y = np.asarray(ds.outputs[n], float)[: Y.shape[0]]
            meas[n], pred[n] = y, Y[:, j]
            rmse[n] = float(np.sqrt(np.mean((y - Y[:, j]) ** 2)))
            sd = float(np.std(y))
            nrmse[n] = float(100 * rmse[n] / sd) if sd > 0 else math.nan
    from idkit.reporting.units import model_units

    mu = model_units(m)
    return Prediction(np.asarray(ds.time, float)[: Y.shape[0]], meas, pred, rmse, nrmse, np.asarray(x0, float),
                      {n: mu[n] for n in meas if mu.get(n)})


@dataclass(frozen=True)
class Certificate:
    """The content of ``cert.json`` with a verdict and a summary.

    Attributes
    ----------
    data : dict
        The certificate (JSON-ready).
    path : str or None
        Where it was written.
    """

    data: dict[str, Any]
    path: str | None = None

    @property
    def verdict(self) -> str:
        """``certified``, ``refuted`` or ``inconclusive``."""
        return str(self.data["verdict"])

    def __repr__(self) -> str:
        from idkit.reporting.display import short_repr

        conds = self.data.get("conditions") or []
        held = sum(1 for c in conds if c.get("holds") is True)
        box = (self.data.get("gain_set") or {}).get("box")
        return short_repr("Certificate", [repr(self.data.get("design")), self.verdict,
                                          f"{held} of {len(conds)} conditions proved",
                                          box and f"gain box over {', '.join(box)}", self.path])

    def _repr_html_(self) -> str:
        """The summary and the conditions table, for Jupyter."""
        from idkit.reporting.display import result_html

        return result_html(f"Certificate: {self.data.get('design')} ({self.verdict})", self.summary(),
                           self.conditions_table(), "gain box: .box_table(); figure: .plot()")

    def conditions_table(self) -> Any:
        """The scalar conditions: id, expression, margin at the design point, rigorous verdict (a DataFrame)."""
        from idkit.reporting.tables import conditions_table

        return conditions_table(self.data)

    def box_table(self, units: Mapping[str, str] | None = None) -> Any:
        """The certified gain box: gain, unit, lower, upper, design value (a DataFrame; empty without a box).

        Parameters
        ----------
        units : mapping, optional
            ``{gain: unit}`` (e.g. ``{g.name: g.unit for g in run.controller.gains}``).
        """
        from idkit.reporting.tables import box_table

        return box_table(self.data, units)

    def summary(self) -> str:
        """The same report as ``idkit certify`` prints."""
        from idkit.certification.summary import certificate_summary

        return certificate_summary(self.data, self.path or "(not written)")

    def to_pandas(self) -> Any:
        """One row per condition and per Riccati/Lyapunov equation, with its verdict."""
        import pandas as pd

        rows = [{"kind": "condition", "id": c["id"], "holds": c["holds"], "value": c.get("value")}
                for c in self.data["conditions"]]
        for r in self.data["riccati"]:
            gcl = r.get("gain_closed_loop") or {}
            rows.append({"kind": "riccati", "id": r["equation"], "holds": bool(r.get("solution_exists") and
                                                                                r.get("positive_definite") and
                                                                                gcl.get("hurwitz", True)),
                         "value": r.get("residual")})
        return pd.DataFrame(rows)

    def plot(self) -> Any:
        """The certificate at a glance; returns the matplotlib Figure.

        Left: the margin of every scalar condition at the design point (green when proved, red when
        refuted, grey when undecided).  Right: the eigenvalues of every closed-loop matrix the
        certificate tests for Hurwitz (``gain_closed_loop``), with the imaginary axis.
        """
        from matplotlib.figure import Figure

        conds = self.data.get("conditions") or []
        loops = [r for r in self.data.get("riccati") or [] if r.get("gain_closed_loop")]
        panels = [p for p, have in (("conditions", conds), ("eigenvalues", loops)) if have] or ["conditions"]
        fig = Figure(figsize=(5.5 * len(panels), 3.6))
        for k, panel in enumerate(panels):
            ax = fig.add_subplot(1, len(panels), k + 1)
            if panel == "conditions":
                colours = {True: "tab:green", False: "tab:red", None: "0.6"}
                vals = [c["value"] if isinstance(c.get("value"), (int, float)) else 0.0 for c in conds]
                ax.barh(range(len(conds)), vals, color=[colours[c.get("holds")] for c in conds])
                ax.set_yticks(range(len(conds)), [c["id"] for c in conds])
                ax.axvline(0.0, color="k", lw=0.8)
                ax.set_xlabel("margin at the design point")
                ax.set_title(f"{self.data.get('design')}: {self.verdict}")
            else:
                for r in loops:
                    ev = np.array((r["gain_closed_loop"].get("eigenvalues") or []), float).reshape(-1, 2)
                    ok = r["gain_closed_loop"].get("hurwitz")
                    ax.plot(ev[:, 0], ev[:, 1], "x" if ok else "o", color="tab:blue" if ok else "tab:red", ms=6,
                            label=r["equation"] if len(loops) <= 4 else None)
                ax.axvline(0.0, color="k", lw=0.8)
                ax.set_xlabel("Re [1/s]")  # continuous-time eigenvalues (the Hurwitz test)
                ax.set_ylabel("Im [1/s]")
                ax.set_title(f"closed-loop eigenvalues ({len(loops)} matrices, exact Hurwitz test)")
                if len(loops) <= 4:
                    ax.legend(fontsize=8)
        fig.tight_layout()
        return fig

    def verify(self, design: str | Path | None = None, params: str | Path | None = None,
               allow_rejected: bool = False) -> list[str]:
        """Re-check from the contents alone (:func:`verify`).

        ``design``: the user's design file the embedded design must equal (needed when it names a
        plant or scenario file: that code is loaded only as the user's own file names it);
        ``params`` / ``allow_rejected``: as given to :func:`certify`.
        """
        return verify(self, design=design, params=params, allow_rejected=allow_rejected)


def certify(design: str | Path, *, params: str | Path | None = None, overrides: Sequence[str] = (),
            box: bool = True, lmi: bool = True, out: str | Path | None = None,
            allow_rejected: bool = False) -> Certificate:
    """Certify a design file (``idkit certify``).

    Parameters
    ----------
    design : path
        Design file (TOML).
    params : path, optional
        Identification result: its 95 % intervals go to the scenario (and its values, for scenarios
        that read a result, such as ``generic``).
    overrides : sequence of str
        ``table.key=value`` items.
    box : bool
        Search a certified gain box.
    lmi : bool
        Also solve the LMI forms.
    out : path, optional
        Write ``cert.json`` there.
    allow_rejected : bool
        Use a result that identification rejected (refused otherwise, :class:`DataError`).
    """
    from idkit.certification.certify import certify as _certify
    from idkit.certification.fromdesign import load_identified, problem_from_design
    from idkit.results import check_result_file

    design = str(design)
    if params is not None:
        check_result_file(params, allow_rejected)
    sets = design_sets(design, overrides, params, allow_rejected)
    identified = load_identified(params) if params is not None else None
    _, problem = problem_from_design(design, sets, identified,
                                     file_overrides=design_sets(design, [], params, allow_rejected))
    cert = _certify(problem, box=box, lmi=lmi)
    if out is not None:
        from idkit.jsonio import write_json_atomic

        write_json_atomic(out, cert)
    return Certificate(cert, str(out) if out is not None else None)


def verify(cert: str | Path | Mapping[str, Any] | Certificate, design: str | Path | None = None,
           params: str | Path | None = None, allow_rejected: bool = False) -> list[str]:
    """Re-check a certificate from its contents alone; returns the problems found (empty: it verifies).

    ``design``: the user's design file the embedded design must equal (``idkit verify --design``);
    ``params``: with it, the identification result the certificate was made with (``--params``;
    applied to the design as ``certify`` did); ``allow_rejected``: it was made with ``--allow-rejected``.
    """
    from idkit.certification.verify import verify_certificate
    from idkit.jsonio import read_json

    if params is not None and design is None:
        from idkit.certification.fromdesign import PARAMS_NEEDS_DESIGN

        raise DataError(PARAMS_NEEDS_DESIGN)
    user = None
    if design is not None:
        from idkit.scenario import load_design

        sets = design_sets(str(design), [], params, allow_rejected) if params is not None else []
        user = load_design(str(design), sets)
    kw: dict[str, Any] = {"user_design": user}
    if design is not None:
        from idkit.certification.fromdesign import load_identified

        kw["identified"] = load_identified(params) if params is not None else None
    if isinstance(cert, Certificate):
        return verify_certificate(cert.data, **kw)
    if isinstance(cert, Mapping):
        return verify_certificate(cert, **kw)
    data = read_json(str(cert), what="certificate")  # duplicate keys, NaN, ... refused
    return verify_certificate(data, source=str(cert), **kw)


class Simulations(list):
    """The runs of a design and their results: a list of ``(Run, SimulationResult)`` with a summary.

    Each ``SimulationResult`` has ``.metrics``, ``.to_pandas()`` and ``.plot()``.
    """

    def __repr__(self) -> str:
        from idkit.reporting.display import short_repr

        labels = [r.label for r, _ in self]
        shown = ", ".join(labels[:6]) + (f", ... ({len(labels)} in all)" if len(labels) > 6 else "")
        return short_repr("Simulations", [f"{len(self)} run{'' if len(self) == 1 else 's'}"
                                          + (f": {shown}" if shown else "")])

    def _repr_html_(self) -> str:
        """The summary and the metrics table with units, for Jupyter."""
        from idkit.reporting.display import result_html

        return result_html(f"Simulations: {len(self)} runs", self.summary(),
                           self.metrics_table() if self else None, "figure: .plot(names); one run: sims[i][1]")

    def select(self, match: Any) -> "Simulations":
        """The runs whose label contains ``match`` (a str) or satisfies it (a callable on the label).

        Parameters
        ----------
        match : str or callable
            ``"_bump"`` keeps ``control1_bump``, ``passive_bump``, ...; ``lambda label: ...`` any rule.
        """
        keep = match if callable(match) else (lambda label: str(match) in label)
        return Simulations((r, s) for r, s in self if keep(r.label))

    def metrics_table(self) -> Any:
        """Tracking RMSE, max error after the transient, control energy, violations per run, units in the columns."""
        from idkit.reporting.tables import metrics_table

        return metrics_table({r.label: s for r, s in self}, runs={r.label: r for r, _ in self})

    def summary(self) -> str:
        """One line per run: tracking RMSE, constraints violated, divergence."""
        lines = []
        for run, res in self:
            m = res.metrics
            if not m.get("finite", True):
                lines.append(f"{run.label:>16}: DIVERGED at t = {m.get('diverged_at_s')} s")
                continue
            errs = ", ".join(f"{k} RMSE {v:.4g}" for k, v in (m.get("tracking_rmse") or {}).items() if v is not None)
            viol = [c["name"] for c in m.get("constraints", []) if c.get("violated")]
            lines.append(f"{run.label:>16}: {errs or 'no tracking error'}; constraints violated: {viol or 'none'}")
        return "\n".join(lines)

    def to_pandas(self) -> Any:
        """Metrics table: one row per run (tracking RMSE and max after the transient per error, violations)."""
        import pandas as pd

        rows = []
        for run, res in self:
            m = res.metrics
            row: dict[str, Any] = {"run": run.label, "finite": m.get("finite")}
            for k, v in (m.get("tracking_rmse") or {}).items():
                row[f"{k}_rmse"] = v
            for k, v in (m.get("tracking_max_after_transient") or {}).items():
                row[f"{k}_max_after_transient"] = v
            row["constraints_violated"] = [c["name"] for c in m.get("constraints", []) if c.get("violated")]
            rows.append(row)
        return pd.DataFrame(rows).set_index("run")

    def plot(self, names: Sequence[str] | None = None, title: str = "") -> Any:
        """Signals of every run overlaid, one axis each, with units and limits; returns the Figure.

        Parameters
        ----------
        names : sequence of str, optional
            Columns of ``SimulationResult.to_pandas()`` to draw (default: the first run's tracking errors).
        title : str
            Figure title (default: the names and the runs).
        """
        from idkit.reporting.plots import plot_compare

        if not self:
            raise DataError("no runs to plot")
        first = self[0][1].to_pandas()
        names = list(names) if names else [n for n in (self[0][0].errors or {}) if n in first] or [first.columns[0]]
        return plot_compare(list(self), names, title=title)


def simulate(design: str | Path, *, params: str | Path | None = None, overrides: Sequence[str] = (),
             corners: bool = False, compile: bool | None = None, allow_rejected: bool = False) -> Simulations:
    """Simulate a design's closed loops (``idkit simulate``).

    Parameters
    ----------
    design : path
        Design file (TOML).
    params : path, optional
        Identification result: the plant's parameters are taken from it (by name; refused for another model).
    overrides : sequence of str
        ``table.key=value`` items.
    corners : bool
        Also run the first controller with the plant at every corner of the result's 95 % intervals.
    compile : bool or None
        Compile the closed loop with the C compiler (None: when one is present).
    allow_rejected : bool
        Use a result that identification rejected (refused otherwise, :class:`DataError`).

    Returns
    -------
    Simulations
        A list of ``(Run, SimulationResult)`` with ``.summary()``, ``.to_pandas()`` (metrics per run)
        and ``.plot()``; each ``SimulationResult`` has ``.metrics``, ``.to_pandas()``, ``.plot()``.
    """
    from idkit.scenario import load_design
    from idkit.simulation.runner import simulate_run

    design = str(design)
    sets = design_sets(design, overrides, params, allow_rejected)
    mod, d = load_design(design, sets)
    runs = identified_runs(mod, list(mod.runs(d)), params, corners=corners, allow_rejected=allow_rejected)
    return Simulations((r, simulate_run(r, compile=compile)) for r in runs)


def tune(design: str | Path, *, params: str | Path | None = None, overrides: Sequence[str] = (),
         method: str | None = None, seed: int | None = None, budget: float | None = None,
         robustness: str | None = None, risk: str | None = None, max_evaluations: int | None = None,
         out: str | Path | None = None, force: bool = False, plots: bool = True, allow_rejected: bool = False,
         threads: int = 2, progress: Any = None) -> Any:
    """Tune a design's free gains (``idkit tune``): the best certified gains over the identified parameters.

    The design file's ``[tune]`` table names the free gains and their bounds, the objective terms
    and weights, the robustness mode and the risk measure (:mod:`idkit.tuning.spec`); the keyword
    options override it.  The result is certified like ``idkit certify`` and re-simulated from the
    tuned design file.

    Parameters
    ----------
    design : path
        Design file (TOML) with a ``[tune]`` table.
    params : path, optional
        Identification result (95 % intervals and covariance; its values for the plant).
    overrides : sequence of str
        ``table.key=value`` items (``tune.*`` included).
    method, seed, budget, robustness, risk, max_evaluations : optional
        Override ``[tune]``'s values (``method``: auto or cmaes; ``budget`` in seconds).
    out : path, optional
        Write the output folder there (atomically; :mod:`idkit.tuning.output`).
    force : bool
        Replace an existing non-empty ``out``.
    plots : bool
        Write the PNG plots into ``out``.
    allow_rejected : bool
        Use a result that identification rejected.
    threads : int
        Simulator threads.
    progress : callable, optional
        Called with the search record after every batch.

    Returns
    -------
    TuneResult
        ``.gains``, ``.certified``, ``.feasible``, ``.status``, ``.summary()``, ``.to_pandas()``, ``.plot()``.
    """
    from idkit.tuning.tune import tune_design

    if out is not None:
        from idkit.jsonio import check_output_dir

        check_output_dir(out, force=force, inputs=[design, params])  # before any work
    options = {"method": method, "seed": seed, "budget": budget, "robustness": robustness, "risk": risk,
               "max_evaluations": max_evaluations}
    res = tune_design(str(design), params=None if params is None else str(params), overrides=overrides,
                      options=options, allow_rejected=allow_rejected, threads=threads, progress=progress)
    if out is not None:
        res.write(out, force=force, plots=plots)
    return res


def design_experiment(model: Any, *, duration: float, dt: float, u_min: float, u_max: float,
                      params: Any = None, options: Mapping[str, Any] | None = None,
                      free: Sequence[str] | None = None, fixed: Mapping[str, float] | None = None,
                      rate_max: float | None = None, state_limits: Mapping[str, tuple[float, float]] | None = None,
                      criterion: str = "D", basis: str = "multisine", band: tuple[float, float] | None = None,
                      levels: int | None = None, robust: int = 0, seed: int = 0,
                      noise: Mapping[str, float] | None = None, max_iter: int = 60, out: str | Path | None = None,
                      force: bool = False, bar: Any = None) -> Any:
    """Optimal experiment design (``idkit design-experiment``): the input that shrinks the intervals.

    Parameters
    ----------
    model : str or Model
        Built-in name, plug-in name, plant file or Model (one input).
    duration, dt : float
        Length of the experiment and sample interval [s].
    u_min, u_max : float
        Amplitude limits of the input.
    params : str or IdentificationReport, optional
        A previous identification: its values, its noise levels and (for a
        robust design) its standard deviations; its build options.
    options : mapping, optional
        Build options of the model (default: the result's).
    free, fixed : optional
        Parameters to design for (default: the identification's default free
        set) and values to hold.
    rate_max : float, optional
        Largest ``|du/dt|``.
    state_limits : mapping, optional
        ``{state: (lo, hi)}``; states with a declared ``limit`` get it by default.
    criterion : {"D", "A", "E"}
        Design criterion (:mod:`idkit.experiment.criteria`).
    basis : {"multisine", "piecewise-constant"}
        Input parametrisation (:mod:`idkit.experiment.basis`).
    band : (float, float), optional
        Frequency band of the multisine (default: 1/T to min(50/T, 0.1 Nyquist)).
    levels : int, optional
        Levels of the piecewise-constant input.
    robust : int
        Parameter samples the criterion is averaged over (0: nominal only).
    seed : int
        Seed of the baselines, the start and the samples.
    noise : mapping, optional
        ``{output: sigma}`` (default: the result's noise levels); names the measured outputs.
    max_iter : int
        IPOPT iterations.
    out : path, optional
        Write ``input.csv``, ``design.json`` and ``design.png`` there (atomically).
    force : bool
        Replace an existing non-empty ``out``.
    bar : tqdm-like, optional
        Progress bar advanced once per IPOPT iteration.

    Returns
    -------
    ExperimentDesign
        ``.design``, ``.baselines``, ``.improvement``, ``.summary()``, ``.to_pandas()``, ``.plot()``.

    Raises
    ------
    DataError
        Bad input (infeasible limits, too short, unknown names, no free parameter).
    UnidentifiableError
        A combination of the free parameters no admissible input identifies.
    SolverError
        With ``out``: the design does not improve on the baselines (nothing written).
    """
    from idkit.experiment.basis import Limits
    from idkit.experiment.design import DesignRequest, design

    if out is not None:
        from idkit.jsonio import check_output_dir

        check_output_dir(out, force=force, inputs=[params] if isinstance(params, (str, Path)) else [])
    rep = None if params is None else _as_report(params)
    opts = dict(options) if options is not None else dict((rep.info.get("options") or {}) if rep else {})
    m = as_model(model, opts)
    if rep is not None:
        rep.check_model(m)
    values = rep.values if rep is not None else {}
    sds = {n: e.std for n, e in rep.parameters.items() if e.std} if rep is not None else {}
    from idkit.experiment.design import result_noise

    nz = dict(noise) if noise else (result_noise(rep) if rep is not None else {})
    req = DesignRequest(m, values=values, free=list(free) if free else None, fixed=dict(fixed or {}), noise=nz,
                        duration=duration, dt=dt, limits=Limits(float(u_min), float(u_max), rate_max),
                        state_limits=dict(state_limits or {}), kind=criterion, basis=basis, band=band,
                        levels=levels, robust=robust, seed=seed, sample_sd=sds)
    res = design(req, max_iter=max_iter, bar=bar)
    if out is not None:
        res.write_folder(out, force=force)
    return res
