"""Units of the names a user sees: states, inputs, outputs, parameters, gains, errors and metrics.

Every plant declares the unit of each state, input, output and parameter
(:class:`idkit.model.Signal`, :class:`idkit.parameters.Parameter`), and every
controller those of its states and gains.  Recorded signals and tracking errors
carry no declaration; :func:`run_units` infers the unit of a tracking error
from the plant states its expression reads (when they all share one unit), and
a reference takes the unit of the error that reads it.  A name whose unit
cannot be found this way gets none (it is never guessed).

The JSON writers of other modules can put a ``unit`` beside each number with
:func:`unit_of` (one name) or :func:`metric_units` (every metric of
``metrics.json``), and :func:`parameter_units` (every parameter of
``result.json``).
"""
from __future__ import annotations

from typing import Any, Iterable, Mapping

__all__ = ["unit_of", "model_units", "add_parameter_units", "run_units", "metric_units", "parameter_units", "label", "power_unit", "per_second",
           "DIMENSIONLESS"]

#: How a declared dimensionless unit is written in the models.
DIMENSIONLESS = "-"


def model_units(model: Any) -> dict[str, str]:
    """Declared units of a plant (:class:`~idkit.model.Model`) or a controller (:class:`~idkit.controller.Controller`).

    Parameters
    ----------
    model : Model or Controller
        A plant gives its states, inputs, outputs and parameters; a controller
        its states and gains.

    Returns
    -------
    dict
        ``name -> unit`` (``"-"`` for declared dimensionless quantities).
    """
    out: dict[str, str] = {}
    for group in ("parameters", "gains"):
        table = getattr(model, group, None)
        if table is not None:
            for p in table:
                out[p.name] = p.unit
    for group in ("outputs", "inputs", "states"):  # states last: a state's unit wins over an output of its name
        for s in getattr(model, group, ()) or ():
            out[s.name] = s.unit
    return out


def unit_of(model: Any, name: str) -> str | None:
    """Unit of ``name`` in a plant or controller, or None when it declares no such name.

    Parameters
    ----------
    model : Model or Controller
        Where ``name`` is declared.
    name : str
        A state, input, output, parameter or gain.

    Returns
    -------
    str or None
        The declared unit (``"-"`` when dimensionless).
    """
    return model_units(model).get(name)


def _error_unit(plant: Any, expr: Any) -> str | None:
    """Common unit of the plant states an error expression reads, or None."""
    import casadi as ca

    units = {s.unit for s, i in zip(plant.states, range(plant.nx)) if ca.depends_on(expr, plant.x[i])}
    return units.pop() if len(units) == 1 else None


def run_units(run: Any) -> dict[str, str]:
    """Units of every name recorded by a closed-loop run (:class:`~idkit.scenario.Run`).

    Plant and controller declarations first; then each tracking error gets the
    unit of the plant states it reads (when they share one), and each
    reference (and its derivatives ``name_d1``, ... as ``unit/s``, ...) the unit
    of an error that reads it.  Signals named after a state or input (e.g. the
    applied voltage) keep that unit.

    Parameters
    ----------
    run : Run
        The run.

    Returns
    -------
    dict
        ``name -> unit``; names without a findable unit are absent.
    """
    import casadi as ca

    out = model_units(run.controller)
    out.update(model_units(run.plant))
    errors = dict(getattr(run, "errors", {}) or {})
    k = 0
    for ref, nder in run.controller.reference_names:
        sym = run.controller.r[k]
        k += nder + 1
        for ename, expr in errors.items():
            if ca.depends_on(expr, sym):
                u = _error_unit(run.plant, expr)
                if u is not None:
                    out.setdefault(ref, u)
                    for j in range(1, nder + 1):
                        out.setdefault(f"{ref}_d{j}", per_second(u, j))
                break
    for ename, expr in errors.items():
        u = _error_unit(run.plant, expr)
        if u is not None:
            out.setdefault(ename, u)
    # a plant signal of the inputs alone (a saturation or dead-zone of an input) keeps the input's unit
    for sname, expr in dict(getattr(run.plant, "signals", {}) or {}).items():
        if sname in out or ca.depends_on(expr, run.plant.x):
            continue
        units = {s.unit for i, s in enumerate(run.plant.inputs) if ca.depends_on(expr, run.plant.u[i])}
        if len(units) == 1:
            out[sname] = units.pop()
    return out


def per_second(unit: str, power: int = 1) -> str:
    """``unit`` divided by ``s^power`` (``m`` -> ``m/s``, ``m/s`` -> ``m/s^2`` is not simplified: ``m/s/s``)."""
    if power <= 0:
        return unit
    tail = "/s" if power == 1 else f"/s^{power}"
    return ("1" if unit in ("", DIMENSIONLESS) else unit) + tail


def power_unit(unit: str, power: int = 2, times_second: bool = False) -> str:
    """``unit^power`` (optionally times s), written plainly: ``V`` -> ``V^2 s``; dimensionless stays ``-``/``s``.

    Parameters
    ----------
    unit : str
        The unit.
    power : int
        Exponent.
    times_second : bool
        Multiply by s (an integral over time).
    """
    if unit in ("", DIMENSIONLESS):
        return "s" if times_second else DIMENSIONLESS
    base = unit if all(c.isalnum() for c in unit) else f"({unit})"
    return f"{base}^{power}" + (" s" if times_second else "")


def metric_units(run: Any, metrics: Mapping[str, Any] | None = None) -> dict[str, dict[str, str]]:
    """Units of the metrics of :func:`idkit.simulation.runner.simulate_run` (``metrics.json``).

    Parameters
    ----------
    run : Run
        The run the metrics are of.
    metrics : dict, optional
        The metrics; names are taken from it when given, else from the run.

    Returns
    -------
    dict
        ``group -> {name -> unit}`` for ``tracking_rmse``,
        ``tracking_max_after_transient`` (the error's unit), ``control_energy``
        (integral of u^2 dt: ``unit(u)^2 s``), ``state_max_abs``, ``final_state``
        (the state's unit), ``constraints`` (the constrained signal's unit), and
        the scalars ``transient_s``, ``dt``, ``wall_s``, ``integration_s``,
        ``compile_s``, ``diverged_at_s`` (``s``) under ``"scalars"``.
        A writer can store it as ``metrics["units"]``.
    """
    u = run_units(run)
    m = metrics or {}
    errs = list(m.get("tracking_rmse", {}) or getattr(run, "errors", {}))
    ins = list(m.get("control_energy", {}) or run.plant.input_names)
    states = list(m.get("state_max_abs", {}) or (run.plant.state_names + run.controller.state_names))
    out: dict[str, dict[str, str]] = {
        "tracking_rmse": {n: u[n] for n in errs if n in u},
        "tracking_max_after_transient": {n: u[n] for n in errs if n in u},
        "control_energy": {n: power_unit(u[n], 2, True) for n in ins if n in u},
        "state_max_abs": {n: u[n] for n in states if n in u},
        "final_state": {n: u[n] for n in states if n in u},
        "constraints": {c.name: u[c.signal] for c in getattr(run, "constraints", ()) if c.signal in u},
        "scalars": {k: "s" for k in ("transient_s", "dt", "wall_s", "integration_s", "compile_s", "diverged_at_s")},
    }
    return out


def parameter_units(model: Any, names: Iterable[str] | None = None) -> dict[str, str]:
    """``parameter -> unit`` of a plant, for the ``unit`` beside each estimate of ``result.json``.

    Parameters
    ----------
    model : Model
        The identified plant.
    names : iterable of str, optional
        Only these parameters (default: all).

    Returns
    -------
    dict
        ``name -> unit``.
    """
    table = {p.name: p.unit for p in model.parameters}
    return {n: table[n] for n in (names if names is not None else table) if n in table}



def add_parameter_units(doc: dict[str, Any], model: Any) -> dict[str, str]:
    """Put a ``unit`` beside each parameter of a ``result.json`` document (in place).

    Parameters
    ----------
    doc : dict
        The document of :meth:`IdentificationResult.to_json`; entries that already
        carry a unit keep it.
    model : Model
        The identified plant, whose declarations give the units.

    Returns
    -------
    dict
        The plant's ``name -> unit`` table (:func:`model_units`), for further fields.
    """
    units = model_units(model)
    for n, entry in doc.get("parameters", {}).items():
        if isinstance(entry, dict) and n in units:
            entry.setdefault("unit", units[n])
    return units

def label(name: str, unit: str | None) -> str:
    """Axis or column label ``name [unit]``; ``[-]`` for dimensionless, the bare name when the unit is unknown."""
    if unit is None or unit == "":
        return name
    return f"{name} [{unit}]"
