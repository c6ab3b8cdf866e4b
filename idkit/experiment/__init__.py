"""Optimal experiment design (``idkit design-experiment``): inputs that shrink the identification's intervals.

Modules: :mod:`~idkit.experiment.fisher` (information and its adjoint from the
identification's sensitivities), :mod:`~idkit.experiment.criteria` (D, A, E),
:mod:`~idkit.experiment.basis` (multisine, piecewise-constant, baselines),
:mod:`~idkit.experiment.problem` (criterion and state limits of an input),
:mod:`~idkit.experiment.optimize` (IPOPT through CasADi),
:mod:`~idkit.experiment.design` (the checked request and the design steps),
:mod:`~idkit.experiment.result` (the typed result and its files).
"""
__all__: list[str] = []
