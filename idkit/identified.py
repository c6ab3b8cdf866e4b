"""Design values and closed-loop runs at an identification's values: what every stage reads from result.json.

The steps shared by ``idkit certify/simulate/tune`` and their API functions: the overrides that
point a scenario at a result (:func:`design_sets`), a run with the plant at the identified values
(:func:`apply_result`) or at the corners of their 95 % intervals (:func:`parameter_corner_runs`),
and a scenario's runs at a result (:func:`identified_runs`).  Below :mod:`idkit.api` and the CLI.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

from idkit.errors import DataError
from idkit.results import IdentificationReport, load_result

__all__ = ["design_sets", "apply_result", "parameter_corner_runs", "identified_runs"]


def design_sets(design: str, overrides: Sequence[str], params: Any, allow_rejected: bool = False) -> list[str]:
    """Overrides plus ``PARAMS_KEY=path`` when the design's scenario reads an identification result itself.

    Parameters
    ----------
    design : str
        The design file.
    overrides : sequence of str
        ``table.key=value`` items.
    params : path or None
        The identification result (``--params``).
    allow_rejected : bool
        ``--allow-rejected``: also set the scenario's ``ALLOW_REJECTED_KEY`` (generic:
        ``plant.allow_rejected``), so that a rejected result is used and recorded.
    """
    import json

    from idkit.design import apply_overrides, read_toml
    from idkit.scenario import load_scenario

    sets = list(overrides)
    if params is None:
        return sets
    data = apply_overrides(read_toml(design), sets, file=str(design))
    name = data.get("scenario")
    if isinstance(name, str):
        mod = load_scenario(name, file=str(design))
        key = getattr(mod, "PARAMS_KEY", None)
        if key:
            sets.append(f"{key}={json.dumps(str(Path(params).resolve()))}")
        allow_key = getattr(mod, "ALLOW_REJECTED_KEY", None)
        if allow_rejected and allow_key:
            sets.append(f"{allow_key}=true")
    return sets


def apply_result(run: Any, report: IdentificationReport) -> Any:
    """``run`` with the plant's parameters taken from an identification result (mapped by name).

    Parameters
    ----------
    run : Run
        A closed-loop run.
    report : IdentificationReport
        The result; refused (:class:`~idkit.errors.DataError`) when it is for another model.
    """
    report.check_model(run.plant)
    params = dict(run.params)
    params.update(report.values)
    return replace(run, params=params)


def parameter_corner_runs(run: Any, report: IdentificationReport, names: Sequence[str] | None = None) -> list[Any]:
    """Runs of ``run`` with the plant at every corner of the result's 95 % intervals (the controller unchanged).

    Parameters
    ----------
    run : Run
        The run at the identified values.
    report : IdentificationReport
        The identification result (checked against the run's plant).
    names : sequence of str, optional
        Parameters to vary (default: every free one with an interval; at most 10).
    """
    report.check_model(run.plant)
    iv = report.intervals
    use = [n for n in (names or iv) if iv[n][0] < iv[n][1]]
    if len(use) > 10:
        raise DataError(f"{len(use)} parameters: 2^{len(use)} corners are too many to run (at most 10); name them",
                        file=report.path)
    out = []
    for i, vals in enumerate(report.corners(use)):
        params = dict(run.params)
        params.update(vals)
        out.append(replace(run, label=f"{run.label}_pcorner{i}", params=params))
    return out


def identified_runs(mod: Any, runs: list[Any], params: str | Path | None, *, corners: bool = False,
                    allow_rejected: bool = False) -> list[Any]:
    """A scenario's runs with the plant at an identification's values, plus the interval corners if asked.

    Scenarios that read the result themselves (``PARAMS_KEY``, e.g. ``generic``, whose controller is
    designed on the identified values) are only checked; for the others the values replace the
    plant's parameters by name in every run.

    Parameters
    ----------
    mod : module
        The scenario module.
    runs : list of Run
        Its runs.
    params : path or None
        The identification result (None: ``runs`` unchanged).
    corners : bool
        Append runs of the first controller at every corner of the 95 % intervals.
    allow_rejected : bool
        Use a result that identification rejected (``--allow-rejected``).

    Raises
    ------
    DataError
        A result for another model, a rejected one (unless allowed), or corners asked without a result.
    """
    if params is None:
        if corners:
            raise DataError("the parameter corners need an identification result (--params result.json)")
        return runs
    rep = load_result(params)
    rep.check_accepted(allow_rejected)
    if getattr(mod, "PARAMS_KEY", None):
        rep.check_model(runs[0].plant)
    else:
        runs = [apply_result(r, rep) for r in runs]
    if corners:
        runs = runs + parameter_corner_runs(runs[0], rep)
    return runs
