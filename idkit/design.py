"""Design files: TOML data validated against dataclass schemas.

A design file is data, never code.  It is parsed with :mod:`tomllib` and every
key is checked against the scenario's schema (nested frozen dataclasses):
an unknown key, a wrong type or a missing value raises
:class:`~idkit.errors.DesignError` naming the file and the dotted key.

Each design file starts with ``scenario = "<name>"``; the name selects the
scenario (see :mod:`idkit.scenarios`) whose ``Design`` class is the schema.

Every number has a validated range.  A field declares its own with
:func:`bounded` (or :func:`positive`, :func:`nonnegative`, :func:`count`,
:func:`seed`, :func:`step`), stored as a :class:`Range` in the field's
metadata; a bound may name a sibling field (``transient`` in ``[0, "t_final"]``).
A float without a declared range must still satisfy ``|x| <= FLOAT_LIMIT``
and an integer ``|n| <= INT_LIMIT``, so that no design value can overflow the
arithmetic that consumes it.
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
from idkit.textfiles import read_text_capped

__all__ = ["read_toml", "parse_design", "apply_overrides", "design_to_dict", "parse_value", "positive", "nonnegative",
           "one_of", "Range", "bounded", "count", "seed", "step", "FLOAT_LIMIT", "INT_LIMIT", "MAX_STEPS",
           "MAX_DESIGN_BYTES"]

#: Largest magnitude of a design float without a declared range.
FLOAT_LIMIT = 1e15
#: Largest magnitude of a design integer without a declared range.
INT_LIMIT = 2**53
#: Most RK4 steps a horizon may hold (``t_final / dt``); see :func:`step`.
MAX_STEPS = 10**9
#: Largest design or pipeline file read.
MAX_DESIGN_BYTES = 16 * 2**20

T = TypeVar("T")


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning every way it can fail into one-line :class:`DesignError`.

    A UTF-8 byte-order mark is accepted.  Missing, directory, unreadable, not UTF-8,
    too large, too deeply nested, syntax errors and integers too long to convert
    are all reported with the file name.
    """
    p = Path(path)
    f = str(p)
    if not f:
        raise DesignError("empty file name")
    text = read_text_capped(p, MAX_DESIGN_BYTES, DesignError, "design file")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(f"not valid TOML: {exc}", file=f) from None
    except RecursionError:
        raise DesignError("not valid TOML: nested too deeply", file=f) from None
    except ValueError as exc:  # e.g. an integer with more digits than Python converts
        raise DesignError(f"not valid TOML: {str(exc).split(';')[0]}", file=f) from None


@dataclasses.dataclass(frozen=True)
class Range:
    """The admissible values of a design field (stored as ``metadata["range"]``).

    Attributes
    ----------
    lo, hi : float, str or None
        Bounds; a string names a sibling field of the same table (e.g. ``"t_final"``).
    lo_open, hi_open : bool
        Whether the bound itself is excluded.
    min_len, max_len : int or None
        Length bounds of an array field (the bounds then apply to each entry).
    steps_of : str or None
        The field is a step of the sibling horizon named here: ``horizon / value``
        must not exceed :data:`MAX_STEPS`.
    """

    lo: float | str | None = None
    hi: float | str | None = None
    lo_open: bool = False
    hi_open: bool = False
    min_len: int | None = None
    max_len: int | None = None
    steps_of: str | None = None

    @staticmethod
    def _bound(b: float | str | None, siblings: Mapping[str, Any]) -> tuple[float | None, str]:
        if isinstance(b, str):
            v = siblings.get(b)
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                return v, f"{b} = {v:.12g}"
            return None, b
        if b is None:
            return None, ""
        return (b if isinstance(b, int) else float(b)), f"{b:.12g}"

    def describe(self, siblings: Mapping[str, Any] | None = None) -> str:
        """The range as text, e.g. ``[0, t_final = 20]``."""
        sib = siblings or {}
        _, lo_t = self._bound(self.lo, sib)
        _, hi_t = self._bound(self.hi, sib)
        return f"{'(' if self.lo_open else '['}{lo_t or '-inf'}, {hi_t or 'inf'}{')' if self.hi_open else ']'}"

    def check(self, value: Any, siblings: Mapping[str, Any]) -> str | None:
        """An error message when ``value`` is outside the range, else None."""
        if isinstance(value, (tuple, list)):
            if self.min_len is not None and len(value) < self.min_len:
                return f"needs at least {self.min_len} entr{'y' if self.min_len == 1 else 'ies'}, got {len(value)}"
            if self.max_len is not None and len(value) > self.max_len:
                return f"has {len(value)} entries, at most {self.max_len} allowed"
            for i, v in enumerate(value):
                msg = self.check(v, siblings)
                if msg:
                    return f"entry {i}: {msg}"
            return None
        if value is None or isinstance(value, bool) or not isinstance(value, (int, float)):
            return None
        lo, _ = self._bound(self.lo, siblings)
        hi, _ = self._bound(self.hi, siblings)
        bad = (lo is not None and (value < lo or (self.lo_open and value == lo))) or \
              (hi is not None and (value > hi or (self.hi_open and value == hi)))
        if bad:
            return f"{value:.12g} is outside {self.describe(siblings)}"
        if self.steps_of is not None:
            horizon = siblings.get(self.steps_of)
            if isinstance(horizon, (int, float)) and value > 0 and horizon / value > MAX_STEPS:
                return (f"{value:g} is too small for {self.steps_of} = {horizon:g}: {horizon / value:.3g} steps, "
                        f"at most {MAX_STEPS:.0e}")
        return None


def _show(value: Any) -> str:
    """A short representation of a value for an error message."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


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
            raise DesignError(f"must be one of {list(args)}, got {_show(value)}", file=file, key=key)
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
            raise DesignError(f"expected a number, got {type(value).__name__} {_show(value)}", file=file, key=key)
        try:
            v = float(value)
        except OverflowError:
            raise DesignError(f"out of range (|x| <= {FLOAT_LIMIT:g})", file=file, key=key) from None
        if not math.isfinite(v):
            raise DesignError("must be finite", file=file, key=key)
        return v
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            shown = f"{value:g}" if isinstance(value, float) else _show(value)
            raise DesignError(f"expected an integer, got {type(value).__name__} {shown}", file=file, key=key)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise DesignError(f"expected true or false, got {_show(value)}", file=file, key=key)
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
    # ranges (declared, else the global magnitude limits), against the given values and the defaults
    values = {n: kwargs[n] if n in kwargs else (f.default if f.default is not dataclasses.MISSING else None)
              for n, f in fields.items()}
    for name, f in fields.items():
        if name not in kwargs and not isinstance(f.metadata.get("range"), Range):
            continue
        key = f"{prefix}.{name}" if prefix else name
        rng = f.metadata.get("range")
        msg = rng.check(values[name], values) if isinstance(rng, Range) else None
        if msg is None and not (isinstance(rng, Range) and rng.lo is not None and rng.hi is not None):
            msg = _magnitude(values[name])  # no declared two-sided range: the global limits
        if msg:
            raise DesignError(msg + ("" if name in kwargs else " (the default value: set it in the file or with --set)"),
                              file=file, key=key)
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise DesignError(str(exc), file=file, key=prefix or None) from None


def _magnitude(value: Any) -> str | None:
    """The global limit on numbers without a declared range (recursing into arrays and tables)."""
    if isinstance(value, bool) or value is None:
        return None
    if isinstance(value, int):
        return None if abs(value) <= INT_LIMIT else f"integer out of range (|n| <= 2**53)"
    if isinstance(value, float):
        return None if abs(value) <= FLOAT_LIMIT else f"{value:g} is out of range (|x| <= {FLOAT_LIMIT:g})"
    if isinstance(value, (tuple, list)):
        for i, v in enumerate(value):
            msg = _magnitude(v)
            if msg:
                return f"entry {i}: {msg}"
    if isinstance(value, dict):
        for k, v in value.items():
            msg = _magnitude(v)
            if msg:
                return f"entry {k!r}: {msg}"
    return None


def parse_value(text: str) -> Any:
    """Parse the right-hand side of ``--set key=value`` as a TOML value (a bare word is a string)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):
        return text
    except ValueError:  # an integer too long to convert: keep the text, the schema refuses it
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
        An item without ``=``, a key given twice, or a dotted key crossing a non-table value.

    Notes
    -----
    Shortening a horizon (``--set simulation.t_final=1``) below the file's
    ``transient`` without setting the transient too moves the transient to
    half the new horizon (as :class:`~idkit.simulation.montecarlo.RunSpec`
    does for its horizon override) and says so on stderr; a transient given
    explicitly beyond the horizon is refused by the schema.
    """
    import copy

    out = copy.deepcopy(data)
    keys: set[str] = set()
    seen: dict[str, str] = {}
    for item in overrides:
        if "=" not in item:
            raise DesignError(f"override {item!r} is not of the form table.key=value", file=file)
        dotted, text = item.split("=", 1)
        parts = dotted.strip().split(".")
        if not all(p.strip() for p in parts):
            raise DesignError(f"override {item!r}: empty key", file=file, key=dotted.strip() or None)
        canon = ".".join(p.strip() for p in parts)
        if canon in keys:  # the later one would silently win: refused, as --vary refuses a repeated key (issue 12)
            raise DesignError(f"set twice ({item!r} after {seen[canon]!r}); give each key once", file=file, key=canon)
        seen[canon] = item
        node = out
        for p in parts[:-1]:
            nxt = node.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise DesignError("is not a table", file=file, key=dotted)
            node = nxt
        node[parts[-1]] = parse_value(text.strip())
        keys.add(".".join(p.strip() for p in parts))
    for k in keys:
        table, _, last = k.rpartition(".")
        tkey = f"{table}.transient" if table else "transient"
        if last != "t_final" or tkey in keys:
            continue
        node = out
        for p in table.split(".") if table else ():
            node = node.get(p) if isinstance(node, dict) else None
        if not isinstance(node, dict):
            continue
        tf, tr = node.get("t_final"), node.get("transient")
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (tf, tr)) and 0 < tf < tr:
            node["transient"] = 0.5 * tf
            import sys

            print(f"idkit: note: {tkey} = {tr:g} is past the overridden horizon {tf:g}; using {0.5 * tf:g} "
                  f"(set {tkey} to choose)", file=sys.stderr)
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


def bounded(default: Any, lo: float | str | None = None, hi: float | str | None = None, *,
            lo_open: bool = False, hi_open: bool = False, min_len: int | None = None,
            max_len: int | None = None, steps_of: str | None = None, check: Any = None) -> Any:
    """A dataclass field with a default and a validated :class:`Range`.

    Parameters
    ----------
    default : Any
        Default value (a number, or a tuple for an array field).
    lo, hi : float, str or None
        Bounds; a string names a sibling field (``hi="t_final"``).
    lo_open, hi_open : bool
        Exclude the bound itself.
    min_len, max_len : int or None
        Length bounds of an array field (``lo``/``hi`` then apply to each entry).
    steps_of : str or None
        Name of the sibling horizon this step divides (``t_final / dt <= MAX_STEPS``).
    check : callable, optional
        Further ``value -> str | None`` check (as ``metadata["check"]``).
    """
    meta: dict[str, Any] = {"range": Range(lo, hi, lo_open, hi_open, min_len, max_len, steps_of)}
    if check is not None:
        meta["check"] = check
    return dataclasses.field(default=default, metadata=meta)


def positive(default: float, hi: float | str | None = None) -> Any:
    """A dataclass field with a default that :func:`parse_design` checks is ``> 0`` (and ``<= hi``)."""
    return bounded(default, 0.0, FLOAT_LIMIT if hi is None else hi, lo_open=True)


def nonnegative(default: float, hi: float | str | None = None) -> Any:
    """A dataclass field with a default that :func:`parse_design` checks is ``>= 0`` (and ``<= hi``)."""
    return bounded(default, 0.0, FLOAT_LIMIT if hi is None else hi)


def count(default: int, lo: int = 0, hi: int = 10**6) -> Any:
    """An integer field (a count, a stride) with a default, checked to lie in ``[lo, hi]``."""
    return bounded(default, lo, hi)


def seed(default: int = 0) -> Any:
    """A random seed: an integer in ``[0, 2**63 - 1]``."""
    return bounded(default, 0, 2**63 - 1)


def step(default: float, horizon: str = "t_final") -> Any:
    """A time step: positive, at most the sibling ``horizon``, and ``horizon / step <= MAX_STEPS``."""
    return bounded(default, 0.0, horizon, lo_open=True, steps_of=horizon)


def one_of(default: str, *choices: str) -> Any:
    """A string field restricted to ``choices`` (checked by :func:`parse_design`)."""
    allowed = (default, *choices)

    def check(v: str) -> str | None:
        return None if v in allowed else f"must be one of {list(allowed)}, got {_show(v)}"

    return dataclasses.field(default=default, metadata={"check": check})
