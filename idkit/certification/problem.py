"""What a scenario hands to the certifier (:mod:`idkit.certification.certify`).

A scenario module's ``certification(design, identified=None)`` returns a
:class:`CertificationProblem`: the paper's conditions (written once, next to
its controller), the values at the design point, the gains over which to
search a certified box, and any Riccati-like equations to solve and certify.
"""
from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from idkit.certification.conditions import Condition

__all__ = ["RiccatiProblem", "CertificationProblem", "Origin", "records_origin"]


@dataclass(frozen=True)
class Origin:
    """Where a :class:`CertificationProblem` comes from, so a certificate can rebuild it.

    Attributes
    ----------
    scenario : str
        The scenario name (``scenario = "..."`` of the design file).
    design : mapping
        The complete validated design as canonical JSON-ready data
        (:func:`idkit.design.design_to_dict`); ``parse_design(design, Design)``
        rebuilds the same design.
    identified : mapping or None
        Identified parameter ranges ``{name: [lo, hi]}`` passed to ``certification``.
    deviations : mapping or None
        ``{"design_file", "changes"}``: every value of ``design`` that differs from the named design
        file (:func:`idkit.certification.sources.design_deviations`); None when the problem was not
        read from a design file.
    """

    scenario: str
    design: Mapping[str, Any]
    identified: Mapping[str, tuple[float, float]] | None = None
    deviations: Mapping[str, Any] | None = None


@dataclass(frozen=True)
class RiccatiProblem:
    """A Riccati-like equation ``A^T P + P A + P M P + Q = 0`` to solve and certify.

    Attributes
    ----------
    equation : str
        Names the paper's equation, e.g. ``"eq20"``.
    A, M, Q : ndarray
        Square matrices; ``M`` and ``Q`` symmetric (``M`` may be indefinite).
    description : str
        How the paper's symbols map to ``A, M, Q``.
    closed_loop_B : ndarray or None
        If given with ``closed_loop_K``, also check that ``A - B K^T`` is Hurwitz.
    """

    equation: str
    A: np.ndarray
    M: np.ndarray
    Q: np.ndarray
    description: str = ""
    closed_loop_B: np.ndarray | None = None
    closed_loop_K: np.ndarray | None = None


@dataclass(frozen=True)
class CertificationProblem:
    """Everything needed to certify one design.

    Attributes
    ----------
    design : str
        Design (scenario) name.
    point : mapping
        Every variable the conditions read, at the design point.
    conditions : list of Condition
        The paper's conditions.
    box_gains : tuple of str
        Gains to vary when searching a certified box (others fixed at ``point``).
    box_limits : mapping
        Optional hard limits ``gain -> (lo, hi)`` for the box search.
    riccati : list of RiccatiProblem
        Riccati-like equations.
    findings : list of str
        Plain sentences computed by the scenario (e.g. a bound measured on a
        simulation, or a re-derivation note).
    extra : mapping
        JSON-ready figures to include in the certificate (e.g. the largest
        admissible beta of 000).
    assumptions : list of str
        What the conditions assume rather than prove (an a-priori value of an unknown constant,
        a parameter range taken from the paper), each sentence saying how to certify without it;
        stated beside the verdict.
    origin : Origin or None
        The scenario, design and identified ranges the problem was built from
        (set by :func:`records_origin`); without it a certificate cannot be re-derived.
    """

    design: str
    point: Mapping[str, float]
    conditions: list[Condition]
    box_gains: tuple[str, ...] = ()
    box_limits: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    riccati: list[RiccatiProblem] = field(default_factory=list)
    findings: list[str] = field(default_factory=list)
    extra: Mapping[str, Any] = field(default_factory=dict)
    assumptions: list[str] = field(default_factory=list)
    origin: Origin | None = None


def _range(v: Any) -> tuple[float, float]:
    """``(lo, hi)`` of an identified entry: a pair, a table with ``ci95``/``range``/``interval``, or a number."""
    if isinstance(v, Mapping):
        for key in ("ci95", "range", "interval"):
            if key in v:
                return float(v[key][0]), float(v[key][1])
        return float(v["value"]), float(v["value"])
    if isinstance(v, (tuple, list)):
        return float(v[0]), float(v[1])
    return float(v), float(v)


def records_origin(scenario: str) -> Callable[[Callable[..., CertificationProblem]], Callable[..., CertificationProblem]]:
    """Decorator for a scenario's ``certification(design, identified=None)``: attach its :class:`Origin`.

    The returned problem carries the scenario name, the design as canonical
    data and the identified ranges, so :func:`idkit.certification.certify.certify`
    embeds them in the certificate and ``idkit verify`` can rebuild the problem
    from the certificate alone.

    Parameters
    ----------
    scenario : str
        The scenario's ``NAME``.
    """
    from idkit.design import design_to_dict

    def deco(fn: Callable[..., CertificationProblem]) -> Callable[..., CertificationProblem]:
        @functools.wraps(fn)
        def wrapper(design: Any, identified: Mapping[str, Any] | None = None) -> CertificationProblem:
            prob = fn(design, identified=identified)
            ident = None if identified is None else {str(k): _range(v) for k, v in identified.items()}
            return dataclasses.replace(prob, origin=Origin(scenario, design_to_dict(design), ident))

        return wrapper

    return deco
