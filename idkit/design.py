"""Design files: TOML data validated against dataclass schemas.

A design file is data, never code.  It is parsed with :mod:`tomllib` and every
key is checked against the scenario's schema (nested frozen dataclasses):
an unknown key, a wrong type or a missing value raises
:class:`~idkit.errors.DesignError` naming the file and the dotted key.

Each design file starts with ``scenario = "<name>"``; the name selects the
scenario (see :mod:`idkit.scenarios`) whose ``Design`` class is the schema.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Mapping, Sequence, TypeVar

from idkit.errors import DesignError

__all__ = ["read_toml", "parse_design", "apply_overrides", "design_to_dict", "parse_value", "positive", "nonnegative",
           "one_of"]

T = TypeVar("T")


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning syntax errors into :class:`DesignError`."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise DesignError("file not found", file=str(p)) from None
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(f"not valid TOML: {exc}", file=str(p)) from None


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _coerce(value: Any, tp: Any, *, file: str | None, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, file=file, key=key)
            except DesignError as exc:
                errors.append(str(exc))
        raise DesignError(f"expected {' or '.join(_type_name(a) for a in args if a is not type(None))}, "
                          f"got {type(value).__name__}", file=file, key=key)
    if origin is typing.Literal:
        if value not in args:
            raise DesignError(f"must be one of {list(args)}, got {value!r}", file=file, key=key)
        return value
    if origin in (list, tuple, Sequence) or tp in (list, tuple):
        if not isinstance(value, list):
            raise DesignError(f"expected an array, got {type(value).__name__}", file=file, key=key)
        inner = args[0] if args else Any
        return tuple(_coerce(v, inner, file=file, key=f"{key}[{i}]") for i, v in enumerate(value))
    if origin in (dict, Mapping) or tp is dict:
        if not isinstance(value, dict):
            raise DesignError(f"expected a table, got {type(value).__name__}", file=file, key=key)
        vt = args[1] if len(args) == 2 else Any
        return {str(k): _coerce(v, vt, file=file, key=f"{key}.{k}") for k, v in value.items()}
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise DesignError(f"expected a table, got {type(value).__name__}", file=file, key=key)
        return parse_design(value, tp, file=file, prefix=key)
    if tp is Any:
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise DesignError(f"expected a number, got {type(value).__name__} {value!r}", file=file, key=key)
        if not math.isfinite(float(value)):
            raise DesignError("must be finite", file=file, key=key)
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise DesignError(f"expected an integer, got {type(value).__name__} {value!r}", file=file, key=key)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise DesignError(f"expected true or false, got {value!r}", file=file, key=key)
        return value
    if tp is str:
        if not isinstance(value, str):
            raise DesignError(f"expected a string, got {type(value).__name__}", file=file, key=key)
        return value
    raise DesignError(f"unsupported schema type {tp!r}", file=file, key=key)


def parse_design(data: Mapping[str, Any], cls: type[T], *, file: str | None = None, prefix: str = "") -> T:
    """Validate ``data`` against dataclass ``cls`` and build it.

    Parameters
    ----------
    data : mapping
        Parsed TOML table.
    cls : dataclass type
        Schema; field defaults make keys optional, fields without a default
        are required.  A field's ``metadata["check"]``, if present, is a
        callable ``value -> str | None`` returning an error message.
    file : str, optional
        File name for error messages.
    prefix : str
        Dotted key of ``data`` inside the file.

    Raises
    ------
    DesignError
        Unknown key, wrong type, missing value or failed check.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    for k in data:
        if k not in fields:
            known = ", ".join(sorted(fields))
            raise DesignError(f"unknown key (known here: {known})", file=file, key=f"{prefix}.{k}" if prefix else k)
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in data:
            val = _coerce(data[name], hints[name], file=file, key=key)
            check = f.metadata.get("check")
            if check is not None:
                msg = check(val)
                if msg:
                    raise DesignError(msg, file=file, key=key)
            kwargs[name] = val
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:  # type: ignore[misc]
            raise DesignError("missing value", file=file, key=key)
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise DesignError(str(exc), file=file, key=prefix or None) from None


def parse_value(text: str) -> Any:
    """Parse the right-hand side of ``--set key=value`` as a TOML value (a bare word is a string)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict[str, Any], overrides: Sequence[str], *, file: str | None = None) -> dict[str, Any]:
    """Apply ``table.key=value`` overrides to parsed TOML data (a deep copy is returned).

    Parameters
    ----------
    data : dict
        Parsed TOML data; it is not modified.
    overrides : sequence of str
        ``table.key=value`` items (``--set``); the dotted key may be nested,
        missing tables are created, and the value is parsed by :func:`parse_value`.
    file : str, optional
        File name for error messages.

    Returns
    -------
    dict
        The overridden copy.

    Raises
    ------
    DesignError
        An item without ``=``, or a dotted key crossing a non-table value.
    """
    import copy

    out = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise DesignError(f"override {item!r} is not of the form table.key=value", file=file)
        dotted, text = item.split("=", 1)
        parts = dotted.strip().split(".")
        node = out
        for p in parts[:-1]:
            nxt = node.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise DesignError("is not a table", file=file, key=dotted)
            node = nxt
        node[parts[-1]] = parse_value(text.strip())
    return out


def design_to_dict(obj: Any) -> Any:
    """A dataclass design as plain JSON-ready data."""
    if dataclasses.is_dataclass(obj):
        return {f.name: design_to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [design_to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: design_to_dict(v) for k, v in obj.items()}
    return obj


def _check_positive(v: float) -> str | None:
    return None if v > 0 else "must be positive"


def _check_nonnegative(v: float) -> str | None:
    return None if v >= 0 else "must not be negative"


def positive(default: float) -> Any:
    """A dataclass field with a default that :func:`parse_design` checks is ``> 0``."""
    return dataclasses.field(default=default, metadata={"check": _check_positive})


def nonnegative(default: float) -> Any:
    """A dataclass field with a default that :func:`parse_design` checks is ``>= 0``."""
    return dataclasses.field(default=default, metadata={"check": _check_nonnegative})


def one_of(default: str, *choices: str) -> Any:
    """A string field restricted to ``choices`` (checked by :func:`parse_design`)."""
    allowed = (default, *choices)

    def check(v: str) -> str | None:
        return None if v in allowed else f"must be one of {list(allowed)}, got {v!r}"

    return dataclasses.field(default=default, metadata={"check": check})
