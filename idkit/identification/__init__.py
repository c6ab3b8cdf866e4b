"""Identification: CSV logs -> open-loop simulator -> grey-box estimator -> result.

Modules: :mod:`~idkit.identification.logs` (reading and validating CSV logs),
:mod:`~idkit.identification.inputs` (the input between samples),
:mod:`~idkit.identification.openloop` (the open-loop CasADi simulator),
:mod:`~idkit.identification.estimator` (the batch estimator and its result),
:mod:`~idkit.identification.baseline` (paper 004's online identifier as a baseline).
"""
from __future__ import annotations

__all__: list[str] = []
