"""What a scenario hands to the certifier (:mod:`idkit.certification.certify`).

A scenario module's ``certification(design, identified=None)`` returns a
:class:`CertificationProblem`: the paper's conditions (written once, next to
its controller), the values at the design point, the gains over which to
search a certified box, and any Riccati-like equations to solve and certify.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from idkit.certification.conditions import Condition

__all__ = ["RiccatiProblem", "CertificationProblem"]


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
    """

    design: str
    point: Mapping[str, float]
    conditions: list[Condition]
    box_gains: tuple[str, ...] = ()
    box_limits: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    riccati: list[RiccatiProblem] = field(default_factory=list)
    findings: list[str] = field(default_factory=list)
    extra: Mapping[str, Any] = field(default_factory=dict)
