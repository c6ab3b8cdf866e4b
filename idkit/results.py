"""Identification results (``result.json``) as typed objects.

:func:`load_result` reads the file written by ``idkit identify`` (or
:func:`idkit.identify`) into an :class:`IdentificationReport`:
``.summary()`` prints the estimates the way MATLAB's ``present`` does
(parameter, estimate, standard deviation, 95 % interval, unit, free/fixed),
``.to_pandas()`` gives the same table as a DataFrame, ``.plot()`` draws the
estimates with their intervals, and ``.values`` / ``.intervals`` / ``.corners()``
feed simulation and certification.  A result is data: it is parsed as JSON and
checked, never executed.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from idkit.errors import DataError

__all__ = ["ParameterEstimate", "IdentificationReport", "load_result", "report_from_json", "check_result_file",
           "build_options"]


@dataclass(frozen=True)
class ParameterEstimate:
    """One identified (or fixed) parameter.

    Attributes
    ----------
    name : str
        Parameter name.
    value : float
        Estimate (or the fixed value).
    std : float or None
        Standard deviation (None when fixed or undetermined).
    ci95 : tuple of float or None
        95 % Gauss-Newton interval, clipped to the declared bounds.
    fixed : bool
        Held fixed during the fit.
    unit : str
        Unit, when the model is known.
    """

    name: str
    value: float
    std: float | None
    ci95: tuple[float, float] | None
    fixed: bool
    unit: str = ""


@dataclass(frozen=True)
class IdentificationReport:
    """An identification result: estimates, fit, identifiability and solver status.

    Attributes
    ----------
    model : str
        Name of the model the result is for (its ``ModelBuilder`` name).
    parameters : dict
        ``name -> ParameterEstimate`` in the model's order.
    fit : dict
        ``rmse`` and ``nrmse_percent`` per measured output.
    solver : dict
        Status, success, iterations, wall time.
    identifiability : dict
        Singular values, condition number, unidentifiable combinations.
    x0 : list of float
        Fitted initial state.
    info : dict
        Data file, hold, noise levels and the rest of the run's facts.
    path : str or None
        The file it was read from.
    verdict : dict
        ``accepted``, ``reasons`` and ``checks`` of identification's acceptance tests
        (:attr:`rejection` says why a result is not to be used).
    """

    model: str
    parameters: dict[str, ParameterEstimate]
    fit: dict[str, Any] = field(default_factory=dict)
    solver: dict[str, Any] = field(default_factory=dict)
    identifiability: dict[str, Any] = field(default_factory=dict)
    x0: list[float] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)
    path: str | None = None
    verdict: dict[str, Any] = field(default_factory=dict)

    # -- acceptance ---------------------------------------------------------------------------------
    @property
    def rejection(self) -> str | None:
        """Why ``idkit identify`` rejected (or did not converge on) this result; None when accepted.

        Read from ``verdict.accepted`` / ``verdict.reasons`` and ``solver.status`` / ``solver.success``
        (a hand-written result without either is taken as accepted).
        """
        reasons = [str(r) for r in (self.verdict.get("reasons") or self.solver.get("reasons") or [])]
        status = self.solver.get("status")
        bad = (self.verdict.get("accepted") is False or self.solver.get("success") is False
               or (isinstance(status, str) and status != "converged"))
        if not bad:
            return None
        head = "rejected by idkit identify (verdict.accepted = false)" if self.verdict.get("accepted") is False \
            else f"not converged (solver status {status!r})"
        return head + (": " + "; ".join(reasons) if reasons else "")

    def check_accepted(self, allow_rejected: bool = False) -> None:
        """Refuse a result that identification rejected or that did not converge.

        Parameters
        ----------
        allow_rejected : bool
            Let it through anyway (``--allow-rejected``); the caller records that.

        Raises
        ------
        DataError
            The result is rejected, naming the file and the verdict's reasons.
        """
        why = self.rejection
        if why is not None and not allow_rejected:
            raise DataError(f"{why}; refusing to use it (pass --allow-rejected to use it anyway)",
                            file=self.path, key="verdict")

    # -- numbers for the rest of idkit --------------------------------------------------------------
    @property
    def values(self) -> dict[str, float]:
        """``{name: value}`` of every parameter in the result (free and fixed)."""
        return {n: p.value for n, p in self.parameters.items()}

    @property
    def free(self) -> list[str]:
        """Names of the parameters that were fitted."""
        return [n for n, p in self.parameters.items() if not p.fixed]

    @property
    def intervals(self) -> dict[str, tuple[float, float]]:
        """``{name: (lo, hi)}`` 95 % intervals of the free parameters that have one."""
        return {n: p.ci95 for n, p in self.parameters.items() if not p.fixed and p.ci95 is not None}

    def corners(self, names: Sequence[str] | None = None) -> list[dict[str, float]]:
        """Parameter values at every corner of the 95 % intervals (``2^k`` dicts, free ones only).

        Parameters
        ----------
        names : sequence of str, optional
            Parameters to vary (default: every free parameter with an interval).
        """
        iv = self.intervals
        use = list(iv) if names is None else list(names)
        missing = [n for n in use if n not in iv]
        if missing:
            raise DataError(f"parameter {missing[0]!r} has no 95 % interval in this result", file=self.path)
        out = []
        for corner in itertools.product(*[iv[n] for n in use]):
            v = self.values
            v.update(dict(zip(use, (float(c) for c in corner))))
            out.append(v)
        return out

    def check_model(self, model: Any) -> None:
        """Refuse a result that was identified for another model.

        Parameters
        ----------
        model : Model
            The plant the values are meant for.

        Raises
        ------
        DataError
            The model names differ, ``x0`` has the wrong length, the result names a parameter the
            model does not declare, or it lacks one of the model's parameters (a parameter held fixed is listed with
            ``"fixed": true``; a missing one would silently take its nominal value).
        """
        if self.model != model.name:
            raise DataError(f"this result is for model {self.model!r}, not {model.name!r}", file=self.path,
                            key="model")
        for n in self.parameters:
            if n not in model.parameters:
                raise DataError(f"parameter {n!r} is not a parameter of model {model.name}", file=self.path,
                                key=n)
        missing = [n for n in model.parameters.names if n not in self.parameters]
        if missing:
            raise DataError(f"the result lacks parameter(s) {', '.join(missing)} of model {model.name} "
                            f"(neither identified nor listed as fixed)", file=self.path, key="parameters")
        nx = len(getattr(model, "state_names", ()) or ())
        if self.x0 and nx and len(self.x0) != nx:
            raise DataError(f"x0 has {len(self.x0)} entries, model {model.name} has {nx} states", file=self.path,
                            key="x0")

    def with_units(self, model: Any) -> "IdentificationReport":
        """A copy whose estimates carry the units declared in ``model``."""
        ps = {n: ParameterEstimate(p.name, p.value, p.std, p.ci95, p.fixed,
                                   model.parameters[n].unit if n in model.parameters else p.unit)
              for n, p in self.parameters.items()}
        return IdentificationReport(self.model, ps, self.fit, self.solver, self.identifiability, self.x0, self.info,
                                    self.path, self.verdict)

    # -- presentation --------------------------------------------------------------------------------
    def summary(self) -> str:
        """A plain-text report like MATLAB's ``present``: the estimates, then fit and status."""
        def num(x: float | None) -> str:
            return "" if x is None or not math.isfinite(x) else f"{x:.6g}"

        lines = [f"Identified model {self.model!r}" + (f" from {self.info.get('data')}" if self.info.get("data") else "")]
        head = f"  {'parameter':<12} {'estimate':>12} {'std':>11} {'95 % interval':>27}  {'unit':<10} status"
        lines += [head, "  " + "-" * (len(head) - 2)]
        for p in self.parameters.values():
            ci = f"[{num(p.ci95[0])}, {num(p.ci95[1])}]" if p.ci95 else ""
            rel = f" ({100 * p.std / abs(p.value):.2g} %)" if p.std is not None and p.value else ""
            lines.append(f"  {p.name:<12} {num(p.value):>12} {num(p.std):>11} {ci:>27}  {p.unit:<10} "
                         f"{'fixed' if p.fixed else 'free' + rel}")
        for n, v in (self.fit.get("rmse") or {}).items():
            nr = (self.fit.get("nrmse_percent") or {}).get(n)
            lines.append(f"  fit {n}: RMSE {v:.4g}" + (f", NRMSE {nr:.3g} %" if isinstance(nr, (int, float)) else ""))
        s = self.solver
        if s:
            lines.append(f"  solver: {s.get('status')}, success {s.get('success')}, {s.get('iterations')} iterations")
        cn = self.identifiability.get("condition_number")
        if isinstance(cn, (int, float)):
            lines.append(f"  identifiability: condition number {cn:.3g}")
        cm = self.info.get("covariance_method")
        if isinstance(cm, dict) and isinstance(cm.get("method"), str):
            bw = cm.get("bandwidth")
            lines.append(f"  intervals from: {cm['method']}" + (f", bandwidth {bw}" if bw else ""))
        from idkit.text import printable

        return "\n".join(printable(line) for line in lines)  # names, units, paths read from files: escaped

    def __str__(self) -> str:
        return self.summary()

    def __repr__(self) -> str:
        from idkit.reporting.display import short_repr

        state = "accepted" if self.rejection is None else "rejected"
        return short_repr("IdentificationReport", [repr(self.model), f"{len(self.free)} free of "
                                                   f"{len(self.parameters)} parameters", state,
                                                   self.path and f"from {self.path}"])

    def _repr_html_(self) -> str:
        """The summary and the estimates table, for Jupyter."""
        from idkit.reporting.display import result_html

        why = self.rejection
        return result_html(f"IdentificationReport: {self.model}", self.summary(), self.to_pandas(),
                           why or "accepted by identification's checks")

    def to_pandas(self) -> Any:
        """The estimates as a ``pandas.DataFrame`` indexed by parameter."""
        import pandas as pd

        rows = [{"parameter": p.name, "estimate": p.value, "std": p.std,
                 "ci95_low": p.ci95[0] if p.ci95 else None, "ci95_high": p.ci95[1] if p.ci95 else None,
                 "unit": p.unit, "fixed": p.fixed} for p in self.parameters.values()]
        return pd.DataFrame(rows).set_index("parameter")

    def plot(self, ax: Any = None) -> Any:
        """Estimates of the free parameters with their 95 % intervals, each row in its own unit.

        Parameters
        ----------
        ax : matplotlib Axes, optional
            Draw the intervals there instead, relative to each estimate in % (one axis for all).

        Returns
        -------
        matplotlib.figure.Figure
            The figure drawn on (that of ``ax`` when given).
        """
        if ax is None:
            from idkit.reporting.study_plots import plot_identified

            doc = {"model": self.model, "parameters": {
                n: {"value": p.value, "ci95": list(p.ci95) if p.ci95 else None, "fixed": p.fixed, "unit": p.unit}
                for n, p in self.parameters.items()}}
            fig = plot_identified(doc)
            if fig is not None:
                return fig
            from matplotlib.figure import Figure

            ax = Figure(figsize=(6, 3)).add_subplot(111)
        names = [n for n in self.free if self.parameters[n].value]
        rel_lo, rel_hi = [], []
        for n in names:
            p = self.parameters[n]
            lo, hi = p.ci95 if p.ci95 else (p.value, p.value)
            rel_lo.append(100 * (p.value - lo) / abs(p.value))
            rel_hi.append(100 * (hi - p.value) / abs(p.value))
        ax.errorbar(range(len(names)), [0.0] * len(names), yerr=[rel_lo, rel_hi], fmt="o", capsize=4)
        ax.axhline(0.0, color="0.7", lw=0.8)
        ax.set_xticks(range(len(names)), names)
        ax.set_ylabel("95 % interval [% of estimate]")
        ax.set_title(f"{self.model}: identified parameters" + ("" if names else " (none with an interval)"))
        return ax.figure


def _finite_or_none(x: Any) -> float | None:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return None
    try:
        v = float(x)
    except OverflowError:  # an integer too large for a float
        return None
    return v if math.isfinite(v) else None


def report_from_json(doc: Mapping[str, Any], path: str | None = None) -> IdentificationReport:
    """Build an :class:`IdentificationReport` from the parsed ``result.json``.

    Parameters
    ----------
    doc : mapping
        The parsed JSON.
    path : str, optional
        The file, for error messages.

    Raises
    ------
    DataError
        No ``model`` or ``parameters``, or a parameter without a finite value or with a bad interval.
    """
    if not isinstance(doc, Mapping):
        raise DataError("not an identification result (expected a JSON object)", file=path)
    model = doc.get("model")
    if not isinstance(model, str):
        raise DataError("no 'model' name (not an identification result)", file=path, key="model")
    params = doc.get("parameters")
    if not isinstance(params, Mapping) or not params:
        raise DataError("no 'parameters' table", file=path, key="parameters")
    out: dict[str, ParameterEstimate] = {}
    for n, e in params.items():
        if not isinstance(e, Mapping):
            raise DataError("parameter entry is not a table", file=path, key=str(n))
        v = _finite_or_none(e.get("value"))
        if v is None:
            raise DataError("value missing or not a finite number", file=path, key=str(n))
        ci = e.get("ci95")
        civ = None
        if ci is not None:
            if not (isinstance(ci, (list, tuple)) and len(ci) == 2):
                raise DataError("ci95 must be [lo, hi]", file=path, key=str(n))
            lo, hi = _finite_or_none(ci[0]), _finite_or_none(ci[1])
            if lo is not None and hi is not None and lo <= hi and not lo <= v <= hi:  # as certify --params
                raise DataError(f"bad 95 % interval: the estimate {v:.6g} lies outside its own 95 % interval "
                                f"[{lo:.6g}, {hi:.6g}]: not a result identify writes", file=path, key=str(n))
            if lo is None or hi is None or not lo <= v <= hi:
                raise DataError(f"bad 95 % interval {list(ci)} for value {v}", file=path, key=str(n))
            civ = (lo, hi)
        fixed = e.get("fixed", False)
        if not isinstance(fixed, bool):  # "no" would read as true (issue 12)
            raise DataError(f"'fixed' must be true or false, got {fixed!r}"[:120], file=path, key=f"{n}.fixed")
        std = e.get("std")
        if std is not None and (_finite_or_none(std) is None or std < 0):
            raise DataError(f"'std' must be a non-negative number or null, got {std!r}"[:120], file=path,
                            key=f"{n}.std")
        unit = e.get("unit")  # written beside each entry by idkit identify (a model, when given, has the last word)
        out[str(n)] = ParameterEstimate(str(n), v, _finite_or_none(std), civ, fixed,
                                        unit[:40] if isinstance(unit, str) and unit.isprintable() else "")
    x0 = doc.get("x0")
    if x0 is not None and not (isinstance(x0, list) and all(_finite_or_none(x) is not None for x in x0)):
        raise DataError(f"'x0' must be a list of finite numbers, got {x0!r}"[:120], file=path, key="x0")
    return IdentificationReport(model, out, dict(doc.get("fit") or {}), dict(doc.get("solver") or {}),
                                dict(doc.get("identifiability") or {}), list(doc.get("x0") or []),
                                dict(doc.get("info") or {}), path,
                                dict(doc.get("verdict") or {}) if isinstance(doc.get("verdict"), Mapping) else {})


def load_result(path: str | Path, model: Any = None) -> IdentificationReport:
    """Read ``result.json`` (from ``idkit identify``) into an :class:`IdentificationReport`.

    Parameters
    ----------
    path : str or Path
        The result file.
    model : Model, str or Path, optional
        When given, the result is checked against it (:meth:`IdentificationReport.check_model`)
        and its units are attached; a string or path is resolved as ``--model`` is (a built-in
        name, an entry point, or a plant file ``path/to/plant.py[:factory]``) and built with the
        result's own build options (``info.options``, e.g. ``input="u"``).

    Raises
    ------
    DataError
        Missing file, invalid JSON, not a result, or a result for another model.
    TypeError
        ``model`` is neither a Model nor a name/path.
    """
    if model is not None and not isinstance(model, (str, Path)) and not (hasattr(model, "name")
                                                                         and hasattr(model, "parameters")):
        raise TypeError(f"load_result: model must be an idkit Model, a model name or a plant file path, "
                        f"not {type(model).__name__}")
    from idkit.jsonio import read_json

    p = str(path)
    doc = read_json(p, what="identification result")
    rep = report_from_json(doc, p)
    if isinstance(model, (str, Path)):
        from idkit.models import resolve_model

        model = resolve_model(str(model), build_options(rep))
    if model is not None:
        rep.check_model(model)
        rep = rep.with_units(model)
    return rep


def build_options(report: IdentificationReport) -> dict[str, Any]:
    """The model build options a result was identified with (``info.options``; ``{}`` when none).

    Parameters
    ----------
    report : IdentificationReport
        The result.

    Raises
    ------
    DataError
        ``info.options`` is present but not a table.
    """
    opts = report.info.get("options")
    if opts is None:
        return {}
    if not isinstance(opts, Mapping):
        raise DataError(f"'info.options' must be a table of build options, got {opts!r}"[:120], file=report.path,
                        key="info.options")
    return dict(opts)


def check_result_file(path: str | Path, allow_rejected: bool = False) -> str | None:
    """Refuse a ``result.json`` that identification rejected (``--params``), unless allowed.

    A file without a ``model`` name (hand-written intervals) is only checked for its
    ``verdict`` / ``solver`` fields when present; other problems are left to the reader that
    follows.

    Parameters
    ----------
    path : str or Path
        The result file.
    allow_rejected : bool
        ``--allow-rejected``: return the reason instead of raising.

    Returns
    -------
    str or None
        Why the result was rejected (only when ``allow_rejected``), or None when it is accepted.

    Raises
    ------
    DataError
        The result is rejected or did not converge (and ``allow_rejected`` is false).
    """
    from idkit.jsonio import read_json

    p = str(path)
    doc = read_json(p, what="identification result")  # bounded: size, depth, digits, duplicate keys
    if not isinstance(doc, Mapping):
        return None
    verdict = doc.get("verdict") if isinstance(doc.get("verdict"), Mapping) else {}
    solver = doc.get("solver") if isinstance(doc.get("solver"), Mapping) else {}
    rep = IdentificationReport(str(doc.get("model")), {}, solver=dict(solver), verdict=dict(verdict), path=p)
    rep.check_accepted(allow_rejected)
    return rep.rejection
