"""Gain design (``idkit tune``): the best certified gains of a design over its identified parameters.

Modules: ``spec`` (the ``[tune]`` table), ``binding`` (where a gain lives in a design file),
``samples`` (parameter samples and risk measures), ``evaluate`` (objective, constraints and
condition margins of candidate gains, batched through the compiled simulator), ``search``
(unit-box coordinates, incumbent, history), ``cmaes`` and ``gradient`` (the optimisers), ``synthesis``
(an LMI state feedback to start from),
``prepare`` (reading a design), ``measure`` (fresh re-simulation), ``tune`` (the steps),
``result`` (:class:`~idkit.tuning.result.TuneResult`), ``plots`` and ``output``.
"""
from __future__ import annotations

__all__: list[str] = []
