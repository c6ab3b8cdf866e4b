"""Certification: a scenario's gain conditions and Riccati equations, proved and re-checkable.

Modules: :mod:`~idkit.certification.problem` (what a scenario hands over),
:mod:`~idkit.certification.conditions` (scalar conditions, floats and balls),
:mod:`~idkit.certification.riccati` and :mod:`~idkit.certification.lmi` (solvers),
:mod:`~idkit.certification.exact` (exact rational checks),
:mod:`~idkit.certification.certify` (the engine that writes and verifies ``cert.json``).
"""
from __future__ import annotations

__all__: list[str] = []
