"""Plant model factories, one module per plant.

Each module exposes ``build(**options) -> Model``.  Use :func:`get_model` to
build one by its command-line name; modules are imported only when asked for.
"""
from __future__ import annotations

import importlib
from typing import Any

from idkit.errors import DesignError
from idkit.model import Model

__all__ = ["MODELS", "get_model"]

MODELS: dict[str, str] = {
    "strict_feedback": "idkit.models.strict_feedback",
    "piezo_boucwen": "idkit.models.piezo_boucwen",
    "boucwen_oscillator": "idkit.models.boucwen_oscillator",
    "seat_mr": "idkit.models.seat_mr",
    "teleop_2dof": "idkit.models.teleop_2dof",
    "ehs_pump": "idkit.models.ehs_pump",
}


def get_model(name: str, **options: Any) -> Model:
    """Build the model registered under ``name``.

    Raises
    ------
    DesignError
        When ``name`` is not a known model.
    """
    if name not in MODELS:
        raise DesignError(f"unknown model {name!r} (known: {', '.join(sorted(MODELS))})", key="model")
    return importlib.import_module(MODELS[name]).build(**options)
