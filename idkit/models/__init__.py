"""Plant model factories: the built-in plants, installed plug-ins and the user's own files.

Each built-in module exposes ``build(**options) -> Model``.  :func:`get_model`
resolves, in this order,

1. a built-in name (:data:`MODELS`),
2. a name registered by an installed package in the entry-point group
   ``idkit.models`` (``[project.entry-points."idkit.models"] my_plant = "pkg.module"``
   or ``"pkg.module:factory"``),
3. a plant file ``path/to/plant.py`` or ``path/to/plant.py:factory``: a Python
   file that defines ``build(**options) -> Model`` with :class:`idkit.ModelBuilder`
   (see :mod:`idkit.userfiles`; the file runs as code).

Modules are imported only when asked for.
"""
from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from idkit.errors import DesignError
from idkit.model import Model

__all__ = ["MODELS", "ENTRY_POINT_GROUP", "get_model", "resolve_model", "plugin_models", "available_models"]

MODELS: dict[str, str] = {
    "strict_feedback": "idkit.models.strict_feedback",
    "piezo_boucwen": "idkit.models.piezo_boucwen",
    "boucwen_oscillator": "idkit.models.boucwen_oscillator",
    "seat_mr": "idkit.models.seat_mr",
    "teleop_2dof": "idkit.models.teleop_2dof",
    "ehs_pump": "idkit.models.ehs_pump",
}

ENTRY_POINT_GROUP = "idkit.models"


def plugin_models(group: str = ENTRY_POINT_GROUP) -> dict[str, Any]:
    """Entry points of installed packages in ``group``: ``{name: EntryPoint}``."""
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group=group)}


def available_models() -> dict[str, str]:
    """Every model name :func:`get_model` knows: ``{name: source}`` (built-in module or entry point)."""
    out = dict(MODELS)
    for name, ep in plugin_models().items():
        out.setdefault(name, f"{ep.value} (entry point)")
    return out


def _from_entry_point(name: str, ep: Any, options: dict[str, Any]) -> Model:
    import inspect

    from idkit.userfiles import call_factory, check_model

    try:
        obj = ep.load()
    except Exception as exc:  # noqa: BLE001 - a broken plug-in: one line naming it
        raise DesignError(f"entry point {name!r} ({ep.value}) of group {ENTRY_POINT_GROUP} does not load: "
                          f"{type(exc).__name__}: {exc}", key="model") from None
    factory = getattr(obj, "build", None) if not callable(obj) or inspect.ismodule(obj) else obj
    if not callable(factory):
        raise DesignError(f"entry point {name!r} ({ep.value}) is neither a factory nor a module with build()",
                          key="model")
    try:
        file = inspect.getsourcefile(factory) or ep.value
    except TypeError:
        file = ep.value
    fname = getattr(factory, "__name__", "build")
    model = call_factory(factory, options, file=file, name=fname)
    code = getattr(factory, "__code__", None)
    return check_model(model, file=file, line=getattr(code, "co_firstlineno", None), name=fname)


def resolve_model(name_or_path: str, options: dict[str, Any] | None = None, *,
                  base: str | Path | None = None) -> Model:
    """Build a model from a built-in name, an entry-point name or a plant file.

    Parameters
    ----------
    name_or_path : str
        ``"ehs_pump"``, a plug-in name, or ``"path/to/plant.py[:factory]"``.
    options : dict, optional
        Build options passed to the factory as keywords.
    base : str or Path, optional
        Directory a relative plant-file path is taken against (a design file's folder).

    Returns
    -------
    Model

    Raises
    ------
    DesignError
        Unknown name; :class:`~idkit.userfiles.UserFileError` for mistakes in a user file.
    """
    opts = dict(options or {})
    if name_or_path in MODELS:
        return importlib.import_module(MODELS[name_or_path]).build(**opts)
    from idkit.userfiles import build_user_model, looks_like_path

    if looks_like_path(name_or_path):
        return build_user_model(name_or_path, opts, base=base)
    plugins = plugin_models()
    if name_or_path in plugins:
        return _from_entry_point(name_or_path, plugins[name_or_path], opts)
    known = sorted(set(MODELS) | set(plugins))
    raise DesignError(f"unknown model {name_or_path!r} (known: {', '.join(known)}; or give a plant file "
                      f"path/to/plant.py)", key="model")


def get_model(name: str, **options: Any) -> Model:
    """Build the model ``name``: a built-in name, an ``idkit.models`` entry point, or a plant file path.

    Parameters
    ----------
    name : str
        See :func:`resolve_model`; a relative file path is taken against the cwd.
    **options
        Build options passed to the factory.

    Raises
    ------
    DesignError
        When ``name`` is not a known model (or a user file has a mistake).
    """
    return resolve_model(name, options)
