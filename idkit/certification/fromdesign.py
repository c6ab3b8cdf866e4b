"""From a design file (and an identification result) to the certification problem, with what deviates.

The steps shared by ``idkit certify`` / ``idkit verify`` (:mod:`idkit.cli.certify`) and the Python API
(:func:`idkit.api.certify`, :func:`idkit.api.verify`), kept below both so that the API never
imports from the CLI:

* :func:`load_identified`: an identification result's 95 % intervals, refused when a point
  estimate lies outside its own interval;
* :func:`effective_identified`: only the ranges that change the problem;
* :func:`problem_from_design`: read, override and validate the design, build the scenario's problem,
  and record every deviation of the certified design from the file
  (:func:`idkit.certification.sources.design_deviations`);
* :func:`design_data_from_file`: the canonical data a certificate embeds.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

from idkit.errors import DataError, DesignError

__all__ = ["load_identified", "effective_identified", "problem_from_design", "design_data_from_file",
           "file_deviations", "with_file_deviations", "PARAMS_NEEDS_DESIGN"]

#: The error of ``idkit verify --params`` (and :func:`idkit.verify`) without a design file.
PARAMS_NEEDS_DESIGN = "--params needs --design (they are compared together with the certificate)"


def _interval(p: str, name: str, entry: Any) -> tuple[float, float]:
    """``(lo, hi)`` of one parameter entry of a result file, with its point estimate inside it."""
    if not isinstance(entry, dict):
        raise DataError("parameter entry is not a table", file=p, key=name)
    ci = entry.get("ci95")
    value = entry.get("value")
    if any(isinstance(v, bool) for v in ([value] + (ci if isinstance(ci, list) else []))):
        raise DataError("needs numbers, not true/false", file=p, key=name)
    try:
        if ci is None or entry.get("fixed"):
            lo = hi = float(entry["value"])
        else:
            lo, hi = float(ci[0]), float(ci[1])
            if len(ci) != 2:
                raise IndexError
    except (KeyError, TypeError, ValueError, IndexError, OverflowError):
        raise DataError("needs 'value' or 'ci95': [lo, hi]", file=p, key=name) from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise DataError(f"bad interval [{lo}, {hi}]", file=p, key=name)
    if value is not None:
        try:
            v = float(value)
        except (TypeError, ValueError, OverflowError):
            raise DataError("'value' is not a number", file=p, key=name) from None
        if not lo <= v <= hi:  # also refuses a NaN estimate
            raise DataError(f"the estimate {v:.6g} lies outside its own 95 % interval [{lo:.6g}, {hi:.6g}]: "
                            f"not a result identify writes", file=p, key=name)
    return lo, hi


def load_identified(path: str | Path) -> dict[str, tuple[float, float]]:
    """Read an identification result's 95 % intervals: ``{name: (lo, hi)}``.

    The file holds ``{"parameters": {name: {"value", "std", "ci95": [lo, hi], "fixed"}}}``;
    a fixed parameter (or one without ``ci95``) gives the degenerate interval ``(value, value)``.

    Parameters
    ----------
    path : path
        The result file.

    Raises
    ------
    DataError
        No parameter table, a bad interval, or a point estimate outside its own interval (exit 2).
    """
    from idkit.jsonio import read_json

    p = str(path)
    data = read_json(p, what="result file")
    params = data.get("parameters") if isinstance(data, dict) else None
    if not isinstance(params, dict) or not params:
        raise DataError("no 'parameters' table", file=p, key="parameters")
    return {name: _interval(p, name, entry) for name, entry in params.items()}


def _fingerprint(problem: Any) -> Any:
    from idkit.jsonio import to_jsonable

    return to_jsonable({"point": dict(problem.point), "extra": dict(problem.extra), "findings": list(problem.findings),
                        "riccati": [[rp.A, rp.M, rp.Q] for rp in problem.riccati],
                        "limits": dict(problem.box_limits), "assumptions": list(problem.assumptions)})


def effective_identified(mod: Any, design: Any, identified: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """The identified ranges that change the scenario's problem (the others are dropped).

    ``idkit certify --params`` keeps only these in the certificate; ``idkit verify`` refuses a
    certificate whose ``identified`` names any other (a range without effect claims nothing).

    Parameters
    ----------
    mod : module
        The scenario module.
    design : object
        The validated design.
    identified : mapping or None
        ``{name: (lo, hi)}``.

    Returns
    -------
    dict or None
        The entries whose removal changes the problem (None when there are none).
    """
    if not identified:
        return None
    if len(identified) > 64:
        raise DataError(f"{len(identified)} identified parameters (at most 64 are checked for their effect)")
    base = _fingerprint(mod.certification(design, identified=dict(identified)))
    keep = {}
    for k in identified:
        rest = {q: v for q, v in identified.items() if q != k}
        if _fingerprint(mod.certification(design, identified=rest or None)) != base:
            keep[k] = identified[k]
    return keep or None


def design_data_from_file(path: str, overrides: Sequence[str] | None = None) -> dict[str, Any]:
    """The canonical data of a validated design file (what a certificate embeds as ``design_data``).

    Parameters
    ----------
    path : str
        The design file (TOML).
    overrides : sequence of str, optional
        ``table.key=value`` overrides (``--set``).
    """
    from idkit.design import design_to_dict
    from idkit.jsonio import to_jsonable
    from idkit.scenario import load_design

    _, design = load_design(path, list(overrides or []))
    return to_jsonable(design_to_dict(design))


def file_deviations(path: str, certified: Mapping[str, Any], file_overrides: Sequence[str] = (),
                    overrides: Sequence[str] = ()) -> dict[str, Any]:
    """Every value of the ``certified`` design data that differs from the design file's own.

    Parameters
    ----------
    path : str
        The design file.
    certified : mapping
        Canonical data of the certified design.
    file_overrides : sequence of str
        Items that belong to the file as used (the ``--params`` key of a scenario that reads a result).
    overrides : sequence of str
        The user's ``--set`` items, named when the file alone does not validate.

    Returns
    -------
    dict
        :func:`idkit.certification.sources.design_deviations`; when the file does not validate without
        the overrides, each overridden key with the file's value None.
    """
    from idkit.certification.sources import design_deviations, flatten_design
    from idkit.jsonio import to_jsonable

    try:
        return design_deviations(design_data_from_file(path, file_overrides), certified, path)
    except DesignError:
        flat = flatten_design(to_jsonable(dict(certified)))
        keys = sorted({item.split("=", 1)[0].strip() for item in overrides if "=" in item})
        changes = [{"key": k, "design_file": None, "certified": flat.get(k)} for k in keys]
        return {"design_file": str(path), "changes": changes}


def _check_runs(mod: Any, design: Any, path: str) -> None:
    """Refuse a design whose runs ``idkit simulate`` refuses (:func:`idkit.simulation.runner.check_run`)."""
    if not hasattr(mod, "runs"):
        return
    from idkit.simulation.runner import check_run

    for run in mod.runs(design):
        check_run(run, file=path)


def problem_from_design(path: str, overrides: Sequence[str], identified: Mapping[str, tuple[float, float]] | None,
                        file_overrides: Sequence[str] = ()) -> tuple[str, Any]:
    """Read and validate a design file and return ``(scenario_name, CertificationProblem)``.

    The problem's :class:`~idkit.certification.problem.Origin` records every deviation of the
    certified design from the file (``deviations``), so the certificate says "certified for a
    modified design" when there is one.

    Parameters
    ----------
    path : str
        The design file (TOML); its ``scenario`` key selects the scenario module.
    overrides : sequence of str
        ``table.key=value`` overrides applied before validation (``--set``, and the ``--params`` key).
    identified : mapping or None
        Identified parameter intervals ``{name: (lo, hi)}`` (:func:`load_identified`),
        passed to the scenario's ``certification``; only those that change the problem are kept
        (:func:`effective_identified`).
    file_overrides : sequence of str
        The items of ``overrides`` that are not deviations (the ``--params`` key).

    Returns
    -------
    (str, CertificationProblem)

    Raises
    ------
    DesignError
        Bad design file, unknown scenario, or a scenario without ``certification``.
    """
    from idkit.design import apply_overrides, read_toml
    from idkit.scenario import design_from_data

    data = apply_overrides(read_toml(path), list(overrides), file=path)
    mod, design = design_from_data(data, path)
    name = mod.NAME
    if not hasattr(mod, "certification"):
        raise DesignError(f"scenario {name!r} has no certification conditions", file=path, key="scenario")
    _check_runs(mod, design, path)  # horizon, step, transient: refused here exactly as simulate refuses them
    # only the identified ranges that change the problem are used (and embedded in the certificate)
    problem = mod.certification(design, identified=effective_identified(mod, design, identified))
    return name, with_file_deviations(problem, path, file_overrides, overrides)


def with_file_deviations(problem: Any, path: str, file_overrides: Sequence[str] = (),
                         overrides: Sequence[str] = ()) -> Any:
    """``problem`` with every deviation of its certified design from the design file ``path`` recorded.

    What ``idkit certify --set`` does, for any caller that builds the certification problem itself (an
    ``idkit run`` pipeline, whose design overrides and identified values differ from the design file):
    the certificate then says "certified for a modified design" and lists each value.

    Parameters
    ----------
    problem : CertificationProblem
        A scenario's problem (its ``origin`` holds the certified design; without one it is returned as is).
    path : str
        The design file the certified design was derived from.
    file_overrides, overrides : sequence of str
        As for :func:`file_deviations`.

    Returns
    -------
    CertificationProblem
        The problem with ``origin.deviations`` set.
    """
    from idkit.jsonio import to_jsonable

    if problem.origin is None:
        return problem
    devs = file_deviations(str(path), to_jsonable(problem.origin.design), file_overrides, overrides)
    return dataclasses.replace(problem, origin=dataclasses.replace(problem.origin, deviations=devs))
