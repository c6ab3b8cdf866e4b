"""idkit: identification and gain design for nonlinear control, built on CasADi.

The public API is imported lazily (``import idkit`` stays fast):

* :class:`ModelBuilder` declares a plant (``idkit.model``);
* :func:`identify`, :func:`predict`: grey-box identification from a CSV log;
* :func:`certify`, :func:`verify`: a design's gain conditions and its certificate;
* :func:`simulate`: a design's closed loops;
* :func:`load_design`, :func:`load_result`: a validated design file, an identification result;
* :func:`montecarlo`: a closed loop over sampled parameters and gains; :func:`run_pipeline`: a
  pipeline file (identify -> certify -> simulate -> report);
* :func:`get_model` (a declared plant), :func:`trim` (an operating point), :func:`plot_gain_slices`
  (slices of a design's condition set).
"""
from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"
__all__ = ["__version__", "ModelBuilder", "identify", "predict", "certify", "verify", "simulate", "load_design",
           "load_result", "montecarlo", "run_pipeline", "get_model", "trim", "plot_gain_slices", "tune",
           "design_experiment"]

_LAZY: dict[str, tuple[str, str]] = {
    "ModelBuilder": ("idkit.model", "ModelBuilder"),
    "identify": ("idkit.api", "identify"),
    "predict": ("idkit.api", "predict"),
    "certify": ("idkit.api", "certify"),
    "verify": ("idkit.api", "verify"),
    "simulate": ("idkit.api", "simulate"),
    "load_design": ("idkit.scenario", "load_design"),
    "load_result": ("idkit.results", "load_result"),
    "montecarlo": ("idkit.studies", "montecarlo"),
    "run_pipeline": ("idkit.pipeline", "run_pipeline"),
    "get_model": ("idkit.models", "get_model"),
    "trim": ("idkit.controllers.library", "trim"),
    "plot_gain_slices": ("idkit.reporting.slices", "plot_gain_slices"),
    "tune": ("idkit.api", "tune"),
    "design_experiment": ("idkit.api", "design_experiment"),
}

_SUBPACKAGES = frozenset({"models", "controllers", "scenarios", "identification", "certification",
                          "simulation", "reporting", "cli", "model", "scenario", "design", "errors", "api",
                          "results", "blocks", "parameters", "controller", "references", "pipeline",
                          "experiment"})


def __getattr__(name: str) -> Any:
    """Import a public name on first use (PEP 562)."""
    if name in _LAZY:
        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(module), attr)
        globals()[name] = value
        return value
    if name in _SUBPACKAGES:  # idkit.models.get_model(...) after a bare ``import idkit``
        return importlib.import_module(f"idkit.{name}")
    raise AttributeError(f"module 'idkit' has no attribute {name!r}")


def __dir__() -> list[str]:
    """Public names, including the lazy ones."""
    return sorted(set(globals()) | set(__all__))
