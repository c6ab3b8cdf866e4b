"""Simulation: closed loops assembled, integrated by compiled fixed-step RK4, sampled.

Modules: :mod:`~idkit.simulation.closedloop` (plant + controller + references),
:mod:`~idkit.simulation.integrator` (the RK4 step with delays),
:mod:`~idkit.simulation.compile` (C compilation and its cache),
:mod:`~idkit.simulation.runner` (``simulate_run``, ``simulate_samples``, ``SimulationResult``),
:mod:`~idkit.simulation.montecarlo` (sampling over identified and certified uncertainty).
"""
from __future__ import annotations

__all__: list[str] = []
