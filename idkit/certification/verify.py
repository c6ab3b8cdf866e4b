"""``idkit verify``: re-derive a certificate from the design embedded in it.

A certificate (:func:`idkit.certification.certify.certify`) embeds the
scenario name, the complete validated design as canonical data and the
identified ranges it used.  :func:`verify_certificate` trusts none of the
stored results.  It

1. bounds the work before any arithmetic (:func:`check_structure`): nesting
   depth, integer and string sizes, finite numbers, and every rational it
   parses (digit counts and decimal exponents), at most 4096 pieces - anything
   absurd is a :class:`~idkit.errors.DataError` (exit 2);
2. runs no code a certificate names: a design naming user files
   (:func:`user_files`) is verified only against the user's own design file,
   compared before anything is built, and rebuilt from it;
3. rebuilds the design (``parse_design``) and the problem through the
   scenario's own ``certification(design, identified)``; identified ranges
   without effect are refused; the stated ``assumptions`` must be the rebuilt
   problem's and the recorded ``deviations`` from the design file must agree
   with the embedded design (:func:`idkit.certification.sources.check_deviations`);
   with the user's design file, every differing value is named;
4. checks that the condition ids and Riccati equations are exactly the
   scenario's, re-evaluates every condition at the design point (ball
   arithmetic, exact inputs) and compares every stored field (floats to
   :data:`RTOL_CLAIM`; a stored enclosure with ``lower > upper`` fails);
5. re-derives ``A, M, Q`` of every Riccati equation from the design, recomputes
   the exact certificate of the stored rational ``P`` against them, the exact
   imaginary-axis proof and the exact ``A - B K^T`` test, solves the equation
   (and its LMI) again and compares every stored field;
6. re-proves every condition on every stored piece of the gain box by
   interval arithmetic (:func:`idkit.certification.conditions.check_box`),
   after checking that the pieces tile the stored box exactly and that it
   contains the design point, compares the pieces' stored bounds and the box's
   texts, and re-checks every face record on the certified box;
7. recomputes the findings and the verdict from the re-checked claims.

``plots`` entries must be bare PNG names (:data:`PLOT_NAME`).  The SHA-256 in
``integrity`` only detects careless edits (anyone can recompute it); it is
reported, but the verification never rests on it.
"""
from __future__ import annotations

import json
import math
import re
from fractions import Fraction
from typing import Any, Mapping

from idkit.certification.fromdesign import effective_identified
from idkit.certification.sources import check_deviations, user_file_hashes, user_file_paths
from idkit.errors import DataError, DesignError

__all__ = ["verify_certificate", "check_structure", "parse_rational", "user_files", "user_file_paths",
           "user_file_hashes", "MAX_NESTING",
           "MAX_RATIONAL_DIGITS", "MAX_EXPONENT", "MAX_PIECES", "RTOL_CLAIM", "RTOL_DIAGNOSTIC", "CERT_FIELDS", "effective_identified",
           "PLOT_NAME"]

#: Deepest nesting of JSON containers accepted in a certificate.
MAX_NESTING = 32
#: Most digits of a rational's numerator or denominator (or of a decimal) accepted.
MAX_RATIONAL_DIGITS = 400
#: Largest magnitude of a decimal exponent accepted (``1e999999999`` is refused).
MAX_EXPONENT = 400
#: Most pieces of a gain box re-proved: what ``idkit certify`` can write (its ``max_leaves``).
MAX_PIECES = 4096
#: Relative tolerance of a stored float claim recomputed by the same code from the same exact inputs
#: (condition values and enclosures, ``extra`` figures, exact relative residuals).
RTOL_CLAIM = 1e-9
#: Relative tolerance of the float solvers' diagnostics (``riccati[].solver``, ``riccati[].lmi``), which are
#: recomputed by solving again; the exact claims do not rest on them.
RTOL_DIAGNOSTIC = 1e-6
#: Fields a version-2 certificate may hold (anything else is refused).
CERT_FIELDS = ("version", "idkit_version", "design", "scenario", "design_data", "plant_parameters", "identified",
               "verdict", "point", "conditions", "riccati", "gain_set", "findings", "extra", "plots", "integrity",
               "user_file_sha256", "deviations", "assumptions")
_NOT_GIVEN: Any = object()
_MAX_STRING = 100_000
_MAX_NODES = 5_000_000
_MAX_INT_BITS = 64

_RAT = re.compile(r"[+-]?(\d+)(?:/(\d+))?", re.ASCII)  # ASCII digits only
_DEC = re.compile(r"[+-]?(\d*)(?:\.(\d*))?(?:[eE]([+-]?\d+))?", re.ASCII)


def _bad(msg: str, source: str | None) -> DataError:
    return DataError(f"malformed certificate: {msg}", file=source)


def check_structure(cert: Any, source: str | None = None) -> None:
    """Refuse a JSON value whose size alone would make verification unbounded.

    Parameters
    ----------
    cert : any
        The parsed JSON.
    source : str, optional
        File name for the message.

    Raises
    ------
    DataError
        Nesting deeper than :data:`MAX_NESTING`, an integer above 64 bits, a
        non-finite number, a string longer than 100,000 characters, or more
        than 5 million values.
    """
    stack: list[tuple[Any, int, str]] = [(cert, 0, "$")]
    nodes = 0
    while stack:
        v, depth, where = stack.pop()
        nodes += 1
        if nodes > _MAX_NODES:
            raise _bad(f"more than {_MAX_NODES} values", source)
        if depth > MAX_NESTING:
            raise _bad(f"nested deeper than {MAX_NESTING} levels at {where[:80]}", source)
        if isinstance(v, dict):
            for k, x in v.items():
                if len(k) > 200:
                    raise _bad(f"a key longer than 200 characters at {where[:80]}", source)
                stack.append((x, depth + 1, f"{where}.{k}"))
        elif isinstance(v, list):
            for i, x in enumerate(v):
                stack.append((x, depth + 1, f"{where}[{i}]"))
        elif isinstance(v, bool) or v is None:
            continue
        elif isinstance(v, int):
            if v.bit_length() > _MAX_INT_BITS:
                raise _bad(f"integer with {len(str(abs(v)))} digits at {where[:80]}", source)
        elif isinstance(v, float):
            if not math.isfinite(v):
                raise _bad(f"non-finite number at {where[:80]}", source)
        elif isinstance(v, str):
            if len(v) > _MAX_STRING:
                raise _bad(f"string of {len(v)} characters at {where[:80]}", source)
        else:
            raise _bad(f"unexpected value of type {type(v).__name__} at {where[:80]}", source)


_NUMBER_FIELDS = ("value", "margin", "lower", "upper")
_BOOL_FIELDS = ("holds", "strict")
_TEXT_FIELDS = ("id", "expression", "method", "source")


def _check_field_types(cert: Mapping[str, Any], source: str | None) -> None:
    """Wrong JSON types in the fields every certificate has are bad input (exit 2), not a refutation (issue 12).

    ``integrity`` must be a table with a text ``sha256``; each entry of ``conditions`` a
    table whose ``holds``/``strict`` are true or false, ``value``/``margin``/``lower``/``upper``
    numbers (or null) and ``id``/``expression``/``method``/``source`` text.
    """
    integ = cert.get("integrity")
    if integ is not None and not (isinstance(integ, dict) and isinstance(integ.get("sha256"), str)):
        raise _bad(f"field 'integrity' must be a table with a text 'sha256', got {integ!r}"[:140], source)
    conds = cert.get("conditions")
    if conds is None:
        return
    if not isinstance(conds, list):
        raise _bad(f"field 'conditions' must be list, got {type(conds).__name__}", source)
    for i, c in enumerate(conds):
        if not isinstance(c, dict):
            raise _bad(f"conditions[{i}] is not a table", source)
        for k in _BOOL_FIELDS:
            if k in c and not isinstance(c[k], bool) and not (k == "holds" and c[k] is None):  # null: not decided
                raise _bad(f"conditions[{i}].{k} must be true or false, got {c[k]!r}"[:140], source)
        for k in _NUMBER_FIELDS:
            v = c.get(k)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
                raise _bad(f"conditions[{i}].{k} must be a number, got {v!r}"[:140], source)
        for k in _TEXT_FIELDS:
            if k in c and c[k] is not None and not isinstance(c[k], str):
                raise _bad(f"conditions[{i}].{k} must be text, got {c[k]!r}"[:140], source)


def parse_rational(x: Any, where: str, source: str | None = None) -> Fraction:
    """An exact rational from certificate text (``"p/q"``, a decimal) or a JSON number, with bounded size.

    Parameters
    ----------
    x : str, int or float
        The stored value.
    where : str
        Its place in the certificate, for the message.
    source : str, optional
        File name for the message.

    Raises
    ------
    DataError
        Not a number, more than :data:`MAX_RATIONAL_DIGITS` digits, a decimal
        exponent beyond :data:`MAX_EXPONENT`, or a zero denominator.
    """
    if isinstance(x, bool):
        raise _bad(f"{where}: expected a number, got {x!r}", source)
    if isinstance(x, int):
        return Fraction(x)
    if isinstance(x, float):
        return Fraction(x)
    if not isinstance(x, str):
        raise _bad(f"{where}: expected a rational as text, got {type(x).__name__}", source)
    t = x.strip()
    m = _RAT.fullmatch(t)
    if m:
        if len(m.group(1)) > MAX_RATIONAL_DIGITS or len(m.group(2) or "") > MAX_RATIONAL_DIGITS:
            raise _bad(f"{where}: rational with more than {MAX_RATIONAL_DIGITS} digits", source)
        if m.group(2) is not None and int(m.group(2)) == 0:
            raise _bad(f"{where}: zero denominator", source)
        return Fraction(t)
    m = _DEC.fullmatch(t)
    if m and (m.group(1) or m.group(2)):
        if len(m.group(1) or "") + len(m.group(2) or "") > MAX_RATIONAL_DIGITS:
            raise _bad(f"{where}: decimal with more than {MAX_RATIONAL_DIGITS} digits", source)
        if m.group(3) is not None:
            digits = m.group(3).lstrip("+-").lstrip("0")
            if len(digits) > 6 or (digits and int(digits) > MAX_EXPONENT):
                raise _bad(f"{where}: decimal exponent beyond +-{MAX_EXPONENT} ({t[:40]!r})", source)
        return Fraction(t)
    raise _bad(f"{where}: not a rational number ({t[:40]!r})", source)


def _get(d: Mapping[str, Any], key: str, types: type | tuple[type, ...], where: str, source: str | None) -> Any:
    if key not in d:
        raise _bad(f"missing field {where}{key!r}", source)
    v = d[key]
    if not isinstance(v, types) or (isinstance(v, bool) and bool not in (types if isinstance(types, tuple)
                                                                          else (types,))):
        names = " or ".join(t.__name__ for t in (types if isinstance(types, tuple) else (types,)))
        raise _bad(f"field {where}{key!r} must be {names}, got {type(v).__name__}", source)
    return v


def _matrix(x: Any, n: int, where: str, source: str | None) -> list[list[Fraction]]:
    if not isinstance(x, list) or len(x) != n or any(not isinstance(r, list) or len(r) != n for r in x):
        raise _bad(f"{where}: expected a {n}x{n} matrix", source)
    return [[parse_rational(v, f"{where}[{i}][{j}]", source) for j, v in enumerate(r)] for i, r in enumerate(x)]


def _identified(x: Any, source: str | None) -> dict[str, tuple[float, float]] | None:
    if x is None:
        return None
    if not isinstance(x, dict):
        raise _bad("field 'identified' must be a table {name: [lo, hi]} or null", source)
    out = {}
    for k, v in x.items():
        if not (isinstance(v, list) and len(v) == 2 and all(isinstance(t, (int, float)) and not isinstance(t, bool)
                                                            for t in v) and v[0] <= v[1]):
            raise _bad(f"identified.{k}: expected [lo, hi] with numbers lo <= hi", source)
        out[k] = (float(v[0]), float(v[1]))
    return out


def user_files(cert: Mapping[str, Any]) -> list[str]:
    """The user files (code or data) a certificate's embedded design names, as ``"where = value"``.

    A scenario that is not built in (a file or an installed plug-in), a generic plant model
    that is not built in, and every string value that looks like a path (``.py``, a path
    separator) under a key that names a file.  ``idkit verify`` rebuilds such a design only
    from the user's own design file (``--design``), never from the certificate.

    Parameters
    ----------
    cert : mapping
        The parsed certificate.
    """
    from idkit.scenario import SCENARIOS

    out: list[str] = []
    name = cert.get("scenario")
    if isinstance(name, str) and name not in SCENARIOS:
        out.append(f"scenario = {name[:80]!r}")
    out += [f"{where} = {v[:80]!r}" for where, v in user_file_paths(cert.get("design_data"))]
    return sorted(out)


def _stored_hashes(cert: Mapping[str, Any], source: str | None) -> dict[str, str]:
    h = cert.get("user_file_sha256")
    if h is None:
        return {}
    wheres = {w for w, _ in user_file_paths(cert.get("design_data"))}
    if not (isinstance(h, dict) and all(isinstance(k, str) and k in wheres and isinstance(v, str)
                                        and re.fullmatch(r"[0-9a-f]{64}", v) for k, v in h.items())):
        raise _bad("field 'user_file_sha256' must map user-file keys of design_data to SHA-256 hex digests", source)
    return dict(h)


def _set_at(data: Any, where: str, value: str) -> None:
    """Set the value at ``design_data.a.b[2].c`` (as :func:`user_file_paths` names it) in ``data``."""
    parts = re.findall(r"\.([^.\[]+)|\[(\d+)\]", where[len("design_data"):])
    cur = data
    for i, (k, n) in enumerate(parts):
        key: Any = int(n) if n else k
        if i == len(parts) - 1:
            cur[key] = value
        else:
            cur = cur[key]


def _file_kind(where: str) -> str:
    if where == "design_data.plant.model":
        return "plant file"
    if where == "design_data.scenario":
        return "scenario file"
    if where.endswith(".params"):
        return "identification result"
    return "file"


def _by_content(cert_data: Any, user_data: Any, hashes: Mapping[str, str]) -> tuple[Any, Any, list[str]]:
    """Both designs with ``design_file`` left out and each hashed user file replaced by its content hash.

    Returns the two normalised designs and the changed files (a user file whose content is not the certified one).
    """
    import copy

    a, b = copy.deepcopy(cert_data), copy.deepcopy(user_data)
    for d in (a, b):
        if isinstance(d, dict):
            d.pop("design_file", None)
    if not hashes:
        return a, b, []
    now = user_file_hashes(user_data)
    upaths = dict(user_file_paths(user_data))
    cpaths = dict(user_file_paths(cert_data))
    changed = []
    for where, h in sorted(hashes.items()):
        if where not in upaths:
            continue
        if now.get(where) != h:
            what = "changed since the certificate was made" if upaths[where] == cpaths.get(where) else \
                f"is not the certified one ({cpaths.get(where, '?')!s:.80})"
            changed.append(f"{_file_kind(where)} {upaths[where]!s:.120} {what} (sha256 "
                           f"{(now.get(where) or 'unreadable')[:16]}..., certified {h[:16]}...): the certificate was "
                           f"proved for the file it hashed")
            continue
        _set_at(a, where, "sha256:" + h)
        _set_at(b, where, "sha256:" + h)
    return a, b, changed


def _rebuild(cert: Mapping[str, Any], source: str | None, user: tuple[Any, Any] | None) -> tuple[Any, Any, Any]:
    """``(scenario module, design, problem)``: from the user's design when given, else from the embedded one."""
    from idkit.design import parse_design
    from idkit.scenario import load_scenario

    ident = _identified(cert.get("identified"), source)
    try:
        if user is not None:  # equal to the embedded design (checked before); the user vouches for its code
            mod, design = user
        else:
            name = _get(cert, "scenario", str, "", source)
            data = _get(cert, "design_data", dict, "", source)
            mod = load_scenario(name)
            design = parse_design(data, mod.Design, file=source, prefix="design_data")
        if not hasattr(mod, "certification"):
            raise DesignError(f"scenario {cert.get('scenario')!r} has no certification conditions")
        problem = mod.certification(design, identified=ident)
    except DesignError as exc:
        raise DataError(f"the embedded design does not validate: {exc}", file=source) from None
    return mod, design, problem


def _check_identified_keys(mod: Any, design: Any, problem: Any, ident: Mapping[str, Any] | None,
                           source: str | None) -> None:
    """Refuse identified ranges that change nothing of the problem (names idkit certify would not keep)."""
    if not ident:
        return
    if len(ident) > 64:
        raise _bad(f"identified names {len(ident)} parameters (at most 64)", source)
    kept = effective_identified(mod, design, ident) or {}
    unused = [k for k in ident if k not in kept]
    if unused:
        raise _bad(f"identified.{unused[0]}: a range without effect on the problem (not a parameter the scenario "
                   f"reads); idkit certify does not write such entries", source)


def _close(a: Any, b: Any, rel: float, where: str = "", scale: float = 0.0) -> str | None:
    """First place where the stored ``a`` and the recomputed ``b`` differ (floats to ``rel``), else None."""
    num = (int, float)
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{where}.{k}".lstrip(".")
            d = _close(a[k], b[k], rel, f"{where}.{k}")
            if d is not None:
                return d
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return where.lstrip(".") or "(top level)"
        flat: list[float] = []
        stack = [b]
        while stack:
            v = stack.pop()
            if isinstance(v, list):
                stack.extend(v)
            elif isinstance(v, num) and not isinstance(v, bool):
                flat.append(abs(float(v)))
        sc = max(flat, default=0.0)
        for i, (x, y) in enumerate(zip(a, b)):
            d = _close(x, y, rel, f"{where}[{i}]", sc)
            if d is not None:
                return d
        return None
    if isinstance(a, num) and isinstance(b, num) and not isinstance(a, bool) and not isinstance(b, bool):
        x, y = float(a), float(b)
        if x == y or abs(x - y) <= rel * max(abs(x), abs(y), scale):
            return None
        return where.lstrip(".") or "(top level)"
    return None if (type(a) is type(b) and a == b) else (where.lstrip(".") or "(top level)")


def _same(a: Any, b: Any) -> bool:
    from idkit.jsonio import to_jsonable

    return to_jsonable(a) == to_jsonable(b)


def _first_difference(a: Any, b: Any, where: str = "") -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{where}.{k}".lstrip(".")
            if a[k] != b[k]:
                return _first_difference(a[k], b[k], f"{where}.{k}")
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            if x != y:
                return _first_difference(x, y, f"{where}[{i}]")
    return where.lstrip(".") or "(top level)"


def _index_tables(stored: list[Any], field: str, key: str, what: str, source: str | None,
                  problems: list[str]) -> dict[str, Mapping[str, Any]]:
    """``key value -> table`` of a certificate's list ``field``; a repeated key is a problem, a
    non-table entry or a key of the wrong type is malformed (exit 2)."""
    index: dict[str, Mapping[str, Any]] = {}
    for i, entry in enumerate(stored):
        if not isinstance(entry, dict):
            raise _bad(f"{field}[{i}] is not a table", source)
        k = _get(entry, key, str, f"{field}[{i}].", source)
        if k in index:
            problems.append(f"{what} {k} is listed twice")
        index[k] = entry
    return index

def _verify_conditions(cert: Mapping[str, Any], problem: Any, source: str | None
                       ) -> tuple[list[str], list[Any], list[dict[str, Any]]]:
    from idkit.certification.conditions import check_point
    from idkit.jsonio import to_jsonable

    problems: list[str] = []
    stored = _get(cert, "conditions", list, "", source)
    by_id = _index_tables(stored, "conditions", "id", "condition", source, problems)
    want = [c.id for c in problem.conditions]
    missing = [c for c in want if c not in by_id]
    extra = [c for c in by_id if c not in set(want)]
    if missing:
        problems.append(f"the scenario's conditions {missing[:5]} are missing from the certificate")
    if extra:
        problems.append(f"the certificate lists conditions {extra[:5]} that the scenario does not have")
    if not missing and not extra and [c.get("id") for c in stored] != want:
        problems.append("the conditions are not in the scenario's order")
    recomputed, fresh_all = [], []
    for c in problem.conditions:
        r = check_point(c, problem.point)
        recomputed.append(r.holds)
        fresh = to_jsonable(dict(r.to_dict(), strict=c.strict, source=c.source))
        fresh_all.append(fresh)
        s = by_id.get(c.id)
        if s is None:
            continue
        lo_s, hi_s = s.get("lower"), s.get("upper")
        if isinstance(lo_s, (int, float)) and isinstance(hi_s, (int, float)) and not lo_s <= hi_s:
            # each bound alone may sit within RTOL_CLAIM of the recomputed one, but not crossed
            problems.append(f"condition {c.id}: stored enclosure [{lo_s!r}, {hi_s!r}] has lower > upper")
        if s.get("holds") is not r.holds:
            problems.append(f"condition {c.id}: stored holds = {s.get('holds')!r} but re-evaluation at the design point "
                            f"gives {r.holds!r} (enclosure [{r.lower:.6g}, {r.upper:.6g}])")
        elif s.get("strict") is not c.strict:
            problems.append(f"condition {c.id}: stored strict = {s.get('strict')!r}, the scenario's is {c.strict!r}")
        elif s.get("expression") != c.expression:
            problems.append(f"condition {c.id}: stored expression differs from the scenario's")
        else:
            d = _close(s, fresh, RTOL_CLAIM)
            if d is not None:
                problems.append(f"condition {c.id}: stored field {d!r} is {s.get(d, '(missing)')!r}, recomputed "
                                f"{fresh.get(d, '(none)')!r} (floats compared to {RTOL_CLAIM:g} relative)")
    return problems, recomputed, fresh_all


def _verify_riccati(cert: Mapping[str, Any], problem: Any, source: str | None) -> tuple[list[str], list[Any]]:
    from idkit.certification.claims import exact_relative_residual, riccati_data, riccati_entry, riccati_status
    from idkit.certification.exact import fmpq_matrix, riccati_certificate
    from idkit.errors import CertificateError
    from idkit.jsonio import to_jsonable

    problems: list[str] = []
    stored = _get(cert, "riccati", list, "", source)
    by_eq = _index_tables(stored, "riccati", "equation", "Riccati equation", source, problems)
    want = [rp.equation for rp in problem.riccati]
    if sorted(want) != sorted(by_eq):
        problems.append(f"the certificate's Riccati equations {sorted(by_eq)} are not the scenario's {sorted(want)}")
    statuses: list[Any] = []
    for rp in problem.riccati:
        e = by_eq.get(rp.equation)
        # every stored field is recomputed: the float solve (and the LMI when stored) again, the exact
        # certificate from the stored rational P against the design's own A, M, Q
        fresh = to_jsonable(riccati_entry(rp, lmi=isinstance(e, dict) and "lmi" in e))
        if e is None:
            statuses.append(riccati_status(fresh)[0])
            continue
        Aq, Mq, Qq = riccati_data(rp)
        n = Aq.nrows()
        expected = dict(fresh)
        reported: set[str] = set()
        ex = e.get("exact")
        if ex is not None:
            if not isinstance(ex, dict):
                raise _bad(f"riccati {rp.equation}: 'exact' is not a table", source)
            P = _matrix(ex.get("P"), n, f"riccati {rp.equation}: exact.P", source)
            si = ex.get("strict_inequality")
            margin = parse_rational(si.get("margin", "0") if isinstance(si, dict) else "0",
                                    f"riccati {rp.equation}: strict_inequality.margin", source)
            try:
                again = to_jsonable(riccati_certificate(Aq, Mq, Qq, fmpq_matrix(P), margin=margin))
            except CertificateError as exc:
                problems.append(f"{rp.equation}: the stored P cannot be checked against the design's A, M, Q ({exc})")
                again = None
                reported.add("exact")
            if again is not None:
                expected["exact"] = again
                expected["exact_relative_residual"] = exact_relative_residual(again)
                expected["P"] = [[float(Fraction(v)) for v in row] for row in again["P"]]
                if _close(ex, again, 0.0) is not None:
                    problems.append(f"{rp.equation}: the stored exact certificate is not the one recomputed from the "
                                    f"design's A, M, Q and the stored P (first difference at "
                                    f"'{_close(ex, again, 0.0)}')")
                    reported.add("exact")
        elif fresh.get("exact") is not None:
            problems.append(f"{rp.equation}: the exact certificate is missing, but solving the design's equation "
                            f"gives a P with one")
            reported |= {"exact", "P", "exact_relative_residual"}
        if _close(e.get("hamiltonian_axis"), fresh["hamiltonian_axis"], 0.0) is not None:
            problems.append(f"{rp.equation}: the stored imaginary-axis proof is not the one recomputed from the design")
            reported.add("hamiltonian_axis")
        gcl = fresh.get("gain_closed_loop")
        if gcl is not None and e.get("gain_closed_loop") is None:
            problems.append(f"{rp.equation}: the A - B K^T check is missing (the scenario defines B and K)")
            reported.add("gain_closed_loop")
        elif gcl is not None and _close(e.get("gain_closed_loop"), gcl, RTOL_CLAIM) is not None:
            problems.append(f"{rp.equation}: the stored A - B K^T check is not the one recomputed from the design")
            reported.add("gain_closed_loop")
        elif gcl is None and e.get("gain_closed_loop") is not None:
            problems.append(f"{rp.equation}: an A - B K^T check is stored, but the scenario defines none")
            reported.add("gain_closed_loop")
        for k in sorted(set(e) | set(expected)):
            if k in reported:
                continue
            if k not in e or k not in expected:
                problems.append(f"{rp.equation}: field {k!r} is {'missing' if k not in e else 'not one idkit writes'}")
                continue
            rel = RTOL_DIAGNOSTIC if k in ("solver", "lmi", "residual", "relative_residual") else RTOL_CLAIM
            d = _close(e[k], expected[k], rel, k)
            if d is not None:
                problems.append(f"{rp.equation}: stored {d!r} is not what solving the design's equation again gives "
                                f"({'float diagnostics' if rel == RTOL_DIAGNOSTIC else 'claims'} compared to "
                                f"{rel:g} relative)")
        statuses.append(riccati_status(expected)[0])
    return problems, statuses


_GS_FIELDS = ("gains", "box", "box_exact", "verified", "reason", "split_order", "leaves", "max_depth", "faces",
              "method", "note")


def _verify_box(cert: Mapping[str, Any], problem: Any, source: str | None, all_hold: bool) -> list[str]:
    """The ``gain_set`` entry: no box, an unverified box (re-tried), or a verified one (every piece re-proved)."""
    problems: list[str] = []
    gs = _get(cert, "gain_set", dict, "", source)
    unknown = sorted(set(gs) - set(_GS_FIELDS))
    if unknown:
        problems.append(f"gain_set has fields idkit does not write: {unknown[:5]}")
    gains = list(problem.box_gains)
    stored_gains = _get(gs, "gains", list, "gain_set.", source)
    if stored_gains != gains:
        problems.append(f"gain_set.gains {stored_gains} are not the scenario's box gains {gains}")
        return problems
    if gs.get("verified") is not True:
        if gs.get("verified") is not False:
            raise _bad("gain_set.verified must be true or false", source)
        return problems + _verify_unverified_box(gs, problem, gains, all_hold, source)
    late = ["gain_set is marked verified, but a condition does not hold at the design point"] if not all_hold else []
    order = _get(gs, "split_order", list, "gain_set.", source)
    if order != gains:
        problems.append(f"gain_set.split_order {order} is not the box gains {gains}")
        return problems
    bx = _stored_box(gs, problem, gains, source, problems)
    if bx is None:
        return problems
    leaves = _get(gs, "leaves", list, "gain_set.", source)
    if not leaves:
        problems.append("gain_set is marked verified but stores no pieces")
        return problems
    if len(leaves) > MAX_PIECES:
        raise _bad(f"gain_set has {len(leaves)} pieces (idkit certify writes at most {MAX_PIECES})", source)
    descr = late + _box_texts(gs, len(gains), len(leaves))
    paths = _tiling(leaves, 16 * len(gains), source, problems)
    if problems:
        return problems + descr
    from idkit.certification.conditions import exact_point

    base = exact_point(problem.point)
    problems += _reprove_pieces(leaves, paths, problem, bx, gains, base)
    if problems:
        return problems + descr
    problems += _verify_faces(gs, problem, bx, gains, base, source)
    return problems + descr


def _verify_unverified_box(gs: Mapping[str, Any], problem: Any, gains: list[str], all_hold: bool,
                           source: str | None) -> list[str]:
    """No box claimed (only the reason is checked), or a box stored as not verified (its proof re-tried)."""
    from idkit.certification.boxes import NO_BOX_FAILING, NO_BOX_FOUND, verify_box

    problems: list[str] = []
    if gs.get("box") is None:
        # no box claimed: only the reason can be checked (certify --no-box writes none)
        allowed = (NO_BOX_FAILING, None) if not all_hold else (NO_BOX_FOUND, None)
        if gs.get("reason") not in allowed or (gs.get("reason") is not None and not gains):
            problems.append(f"gain_set.reason {gs.get('reason')!r} is not what certify writes here")
        if sorted(gs) != sorted(["gains", "box", "verified"] + (["reason"] if "reason" in gs else [])):
            problems.append("gain_set stores pieces, faces or texts without a box")
        return problems
    # a box stored as not verified: recompute its proof attempt with certify's budget
    if not all_hold:
        return ["gain_set stores a box, but a condition does not hold at the design point"]
    bx_raw = _get(gs, "box_exact", dict, "gain_set.", source)
    if sorted(bx_raw) != sorted(gains):
        return ["gain_set.box_exact does not name exactly the box gains"]
    bx0 = {}
    for g in gains:
        iv = bx_raw[g]
        if not (isinstance(iv, list) and len(iv) == 2):
            raise _bad(f"gain_set.box_exact.{g} must be [lo, hi]", source)
        bx0[g] = tuple(parse_rational(v, f"gain_set.box_exact.{g}", source) for v in iv)
    res = verify_box(problem.conditions, problem.point, bx0, gains, max_depth=16 * len(gains), max_leaves=MAX_PIECES)
    if res["verified"]:
        problems.append("gain_set.verified is false, but the stored box is proved (recomputed)")
    elif gs.get("reason") != res["reason"] or gs.get("leaves") != [] or gs.get("faces") != []:
        problems.append("gain_set: the reason, pieces or faces of the unverified box are not the recomputed ones")
    return problems


def _stored_box(gs: Mapping[str, Any], problem: Any, gains: list[str], source: str | None,
                problems: list[str]) -> dict[str, tuple[Fraction, Fraction]] | None:
    """The exact stored box (None when it does not name the box gains); its float copy and the point checked."""
    bx_raw = _get(gs, "box_exact", dict, "gain_set.", source)
    fl = _get(gs, "box", dict, "gain_set.", source)
    if sorted(bx_raw) != sorted(gains) or sorted(fl) != sorted(gains):
        problems.append("gain_set.box_exact / box do not name exactly the box gains")
        return None
    bx: dict[str, tuple[Fraction, Fraction]] = {}
    for g in gains:
        iv = bx_raw[g]
        if not (isinstance(iv, list) and len(iv) == 2):
            raise _bad(f"gain_set.box_exact.{g} must be [lo, hi]", source)
        lo, hi = (parse_rational(v, f"gain_set.box_exact.{g}", source) for v in iv)
        if max(abs(lo), abs(hi)) > Fraction(1.7976931348623157e308):
            raise _bad(f"gain_set.box_exact.{g}: an end beyond the largest float (about 1.8e308)", source)
        bx[g] = (lo, hi)
        if not lo <= hi:
            problems.append(f"gain_set: empty interval for {g}")
        f = fl[g]
        if not (isinstance(f, list) and len(f) == 2 and f[0] == float(lo) and f[1] == float(hi)):
            problems.append(f"gain_set: float box for {g} differs from the exact box")
        pt = Fraction(problem.point[g])
        if not lo <= pt <= hi:
            problems.append(f"gain_set: the design point {g} = {float(pt):g} is outside the box")
    return bx


def _box_texts(gs: Mapping[str, Any], d: int, n_leaves: int) -> list[str]:
    """``max_depth``, ``method``, ``note`` and ``reason`` of a verified box must be what certify writes."""
    from idkit.certification.boxes import BOX_METHOD, BOX_NOTE, proved_reason

    out = []
    if gs.get("max_depth") != 16 * d or isinstance(gs.get("max_depth"), bool):
        out.append(f"gain_set.max_depth {gs.get('max_depth')!r} is not idkit certify's {16 * d}")
    if gs.get("method") != BOX_METHOD:
        out.append("gain_set.method is not the method idkit uses")
    if gs.get("note") != BOX_NOTE:
        out.append("gain_set.note is not the note idkit writes")
    if gs.get("reason") != proved_reason(n_leaves):
        out.append(f"gain_set.reason {gs.get('reason')!r} is not {proved_reason(n_leaves)!r}")
    return out


def _tiling(leaves: list[Any], max_depth: int, source: str | None, problems: list[str]) -> list[str]:
    """The pieces' paths; repeated, unordered, overlapping pieces or a Kraft sum other than 1 are problems."""
    paths = []
    for i, lf in enumerate(leaves):
        p = lf.get("path") if isinstance(lf, dict) else None
        if not isinstance(p, str) or set(p) - {"0", "1"} or len(p) > max_depth:
            raise _bad(f"gain_set.leaves[{i}].path must be a string of 0/1 of length <= {max_depth}", source)
        if sorted(lf) != ["min_lower", "min_lower_nonstrict", "path"]:
            raise _bad(f"gain_set.leaves[{i}] must hold exactly path, min_lower, min_lower_nonstrict", source)
        paths.append(p)
    if len(set(paths)) != len(paths):
        problems.append("gain_set pieces repeat")
    if paths != sorted(paths):
        problems.append("gain_set pieces are not in order")
    ps = sorted(paths)
    for a, b in zip(ps, ps[1:]):
        if b.startswith(a):
            problems.append(f"gain_set pieces overlap ({a!r} is a prefix of {b!r})")
            break
    longest = max(len(p) for p in paths)
    kraft = sum(1 << (longest - len(p)) for p in paths)
    if kraft != 1 << longest:
        problems.append(f"gain_set pieces do not tile the box (Kraft sum {Fraction(kraft, 1 << longest)})")
    return paths


def _reprove_pieces(leaves: list[Any], paths: list[str], problem: Any, bx: Mapping[str, tuple[Fraction, Fraction]],
                    gains: list[str], base: Any) -> list[str]:
    """Every condition re-proved on every piece, and each piece's stored lower bounds recomputed."""
    from idkit.certification.boxes import box_leaves, eval_box

    for lf, p in zip(leaves, paths):
        state, worst, wid = eval_box(problem.conditions, problem.point, box_leaves(bx, gains, p), base)
        if state is not True:
            return [f"gain_set: condition {wid} is not proved on piece {p!r} "
                    f"({'violated at a point of it' if state is False else 'inconclusive'}; recomputed)"]
        d = _close({"a": lf["min_lower"], "b": lf["min_lower_nonstrict"]},
                   {"a": worst["strict"], "b": worst["nonstrict"]}, RTOL_CLAIM)
        if d is not None:
            return [f"gain_set: the stored lower bounds of piece {p!r} are not the recomputed ones"]
    return []


def _rederive_faces(faces: list[Any], problem: Any, bx: Mapping[str, tuple[Fraction, Fraction]],
                    gains: list[str]) -> list[str]:
    """Re-run the deterministic box search (as ``certify`` does) and compare the box and every face record with it.

    A face's ``beyond`` is where the search stopped; it is not taken from the record itself.
    """
    from idkit.certification.boxes import box_faces, find_box
    from idkit.jsonio import to_jsonable

    point = dict(problem.point)
    search: list[dict[str, Any]] = []
    found = find_box(problem.conditions, point, gains, problem.box_limits, faces=search)
    if found is None:
        return ["gain_set: idkit's box search from this design finds no box, but the certificate stores one"]
    if {g: (Fraction(a), Fraction(b)) for g, (a, b) in found.items()} != dict(bx):
        diff = [g for g in gains if (Fraction(found[g][0]), Fraction(found[g][1])) != bx[g]]
        return [f"gain_set.box_exact is not the box idkit's search finds from this design (differs in "
                f"{', '.join(diff[:4])})"]
    want = to_jsonable(box_faces(problem.conditions, point, found, gains, problem.box_limits, search))
    problems = []
    for f, w in zip(faces, want):
        if _canon(f) != _canon(w) and all(_canon(f.get(k)) == _canon(w.get(k)) for k in ("bound_by", "beyond",
                                                                                          "condition")):
            fields = sorted(k for k in set(f) | set(w) if _canon(f.get(k)) != _canon(w.get(k)))
            problems.append(f"gain_set.faces: the {f['side']} face of {f['gain']}: stored {', '.join(fields[:4])} "
                            f"differ(s) from the record the search from the design gives")
        elif _canon(f) != _canon(w):
            problems.append(f"gain_set.faces: the {f['side']} face of {f['gain']} claims {f['bound_by']!r} with "
                            f"beyond = {f['beyond']}, but the search from the design stops it at beyond = "
                            f"{w['beyond']} ({w['bound_by']}{' ' + str(w['condition']) if w['condition'] else ''})")
    return problems


def _canon(x: Any) -> str:
    return json.dumps(x, sort_keys=True)


def _verify_faces(gs: Mapping[str, Any], problem: Any, bx: Mapping[str, tuple[Fraction, Fraction]],
                  gains: list[str], base: Any, source: str | None) -> list[str]:
    """Each face: present once, its ``beyond`` outward, and the claim about the box with that face moved re-proved."""
    from idkit.certification.boxes import (FACE_DEPTH, FACE_KINDS, FACE_LEAVES, box_leaves, face_box, face_note,
                                             face_target, verify_box)
    from idkit.certification.conditions import check_box

    faces = gs.get("faces")
    if not isinstance(faces, list):
        raise _bad("gain_set.faces must be a list of face records", source)
    problems: list[str] = []
    want = [(g, s) for g in gains for s in ("lower", "upper")]
    got = []
    for i, f in enumerate(faces):
        if not isinstance(f, dict):
            raise _bad(f"gain_set.faces[{i}] is not a table", source)
        for k, t in (("gain", str), ("side", str), ("bound_by", str), ("beyond", str), ("note", str),
                     ("refuted", bool)):
            _get(f, k, t, f"gain_set.faces[{i}].", source)
        if sorted(f) != sorted(["gain", "side", "bound_by", "beyond", "note", "refuted", "condition", "witness"]):
            raise _bad(f"gain_set.faces[{i}] must hold exactly gain, side, bound_by, condition, beyond, refuted, "
                       f"witness, note", source)
        got.append((f["gain"], f["side"]))
    if got != want:
        miss = [f"{g} {s}" for g, s in want if (g, s) not in got]
        problems.append(f"gain_set.faces do not record every face once, in order ({'missing: ' + ', '.join(miss[:4]) if miss else 'repeated or reordered'})")
        return problems
    problems += _rederive_faces(faces, problem, bx, gains)
    conds = {c.id: c for c in problem.conditions}
    depth = FACE_DEPTH * len(gains)
    for f in faces:
        g, side, kind = f["gain"], f["side"], f["bound_by"]
        label = f"gain_set.faces: the {side} face of {g}"
        if kind not in FACE_KINDS:
            problems.append(f"{label}: bound_by {kind!r} is not one of {', '.join(FACE_KINDS)}")
            continue
        bey = parse_rational(f["beyond"], f"gain_set.faces {g} {side} beyond", source)
        if f["beyond"] != str(bey) or f["note"] != face_note(f):
            problems.append(f"{label}: its beyond/note text is not what idkit writes for this record")
            continue
        lo, hi = bx[g]
        if not (bey < lo if side == "lower" else bey > hi):
            problems.append(f"{label}: beyond = {float(bey):g} does not move it outwards")
            continue
        lim_kind, lim = face_target(problem.point, g, side, problem.box_limits)
        if kind in ("search limit", "box limit") and (kind != lim_kind or bey != lim):
            problems.append(f"{label}: claims the {kind}, but that limit is the {lim_kind} at {float(lim):g}")
            continue
        moved = face_box(bx, g, side, bey)
        cid = f["condition"]
        if kind == "condition":
            if cid not in conds:
                problems.append(f"{label}: the binding condition {cid!r} is not one of the scenario's")
                continue
            if f["refuted"]:
                w = f["witness"]
                if not (isinstance(w, dict) and sorted(w) == ["box", "piece"] and isinstance(w["piece"], str)
                        and not set(w["piece"]) - {"0", "1"} and len(w["piece"]) <= depth
                        and isinstance(w["box"], dict) and sorted(w["box"]) == sorted(gains)):
                    raise _bad(f"{label}: witness must be {{box, piece}} with a 0/1 piece of length <= {depth}", source)
                wb = {k: tuple(parse_rational(v, f"{label} witness {k}", source) for v in w["box"][k])
                      for k in gains}
                if wb != moved:
                    problems.append(f"{label}: the witness box is not the certified box with exactly this face moved "
                                    f"to beyond")
                    continue
                if check_box(conds[cid], problem.point, box_leaves(moved, gains, w["piece"]), base).holds is not False:
                    problems.append(f"{label}: the witness that {cid} binds it does not re-verify")
                continue
            if f["witness"] is not None:
                problems.append(f"{label}: a witness is stored for a condition only claimed not provable")
                continue
            res = verify_box([conds[cid]], problem.point, moved, gains, max_depth=depth, max_leaves=FACE_LEAVES,
                             base=base)
            if res["verified"]:
                problems.append(f"{label}: {cid} is claimed not provable with the face moved, but it is proved there")
            continue
        if cid is not None or f["witness"] is not None or f["refuted"]:
            problems.append(f"{label}: bound_by {kind!r} names a condition or a witness")
            continue
        res = verify_box(problem.conditions, problem.point, moved, gains, max_depth=depth, max_leaves=FACE_LEAVES,
                         base=base)
        if kind == "search budget":
            if res["verified"] or res.get("failed_condition"):
                problems.append(f"{label}: claims the search budget, but the check "
                                f"{'proves every condition' if res['verified'] else 'fails ' + str(res['failed_condition'])} there")
        elif not res["verified"]:
            problems.append(f"{label}: claims {kind!r} (every condition proved with the face at {float(bey):g}), but "
                            f"{res.get('failed_condition') or 'the check'} fails there")
    return problems


def verify_certificate(cert: Any, *, design_data: Mapping[str, Any] | None = None,
                       identified: Any = _NOT_GIVEN, user_design: tuple[Any, Any] | None = None,
                       source: str | None = None, notes: list[str] | None = None) -> list[str]:
    """Re-derive a certificate from the design embedded in it and re-prove every claim.

    Parameters
    ----------
    cert : any
        The parsed JSON of ``cert.json``.
    design_data : mapping, optional
        Canonical design data (``design_to_dict`` of a validated design) that the embedded design
        must equal (``idkit verify --design FILE``).  Compared before anything is built.
    identified : mapping or None, optional
        With ``design_data``: the identified ranges ``{name: (lo, hi)}`` the user gives
        (``--params``; None for none) that the embedded ``identified`` must equal.  Not given:
        None is assumed when ``design_data`` is given.
    user_design : (module, design), optional
        The user's scenario module and validated design (``load_design``) behind ``design_data``;
        a design naming user code is rebuilt from it.
    source : str, optional
        File name for messages.
    notes : list, optional
        Filled with plain remarks that are not failures (identified ranges used, another idkit version).

    Returns
    -------
    list of str
        Reasons the certificate does not verify; empty when it does.

    Raises
    ------
    DataError
        The certificate is malformed: not a JSON object, absurd sizes
        (:func:`check_structure`, :func:`parse_rational`), wrong types, an embedded design
        that does not validate, or a design naming user files (:func:`user_files`) without the
        user's own equal design file (exit code 2).
    """
    from idkit.certification.claims import CERT_VERSION, verdict_of
    from idkit.jsonio import to_jsonable

    if not isinstance(cert, dict):
        raise _bad("not a JSON object", source)
    check_structure(cert, source)
    version = cert.get("version")
    if not isinstance(version, int) or isinstance(version, bool):
        raise _bad(f"field 'version' must be an integer, got {version!r}"[:120], source)
    _check_field_types(cert, source)
    if version != CERT_VERSION or cert.get("design_data") is None:
        return [f"certificate version {version!r} does not embed its design (needs version {CERT_VERSION}): it cannot "
                f"be re-derived; certify the design again"]
    if user_design is not None and design_data is None:
        from idkit.design import design_to_dict

        design_data = to_jsonable(design_to_dict(user_design[1]))
    names = user_files(cert)
    if names and design_data is None:
        raise DataError(f"not verified: its design names user files ({'; '.join(names[:2])}); idkit verify runs no "
                        f"code and reads no file a certificate names: give your own design file with --design FILE",
                        file=source)
    ident_raw = cert.get("identified")
    _identified(ident_raw, source)
    if design_data is not None:
        differ = _against_given_design(cert, design_data, identified, user_design, source)
        if differ:
            return differ
    problems = _check_fields(cert, source)
    verdict = _get(cert, "verdict", str, "", source)
    mod, design, problem = _rebuild(cert, source, user_design if names else None)
    ident = _identified(ident_raw, source)
    _check_identified_keys(mod, design, problem, ident, source)
    if ident and notes is not None and (identified is _NOT_GIVEN or identified is None):  # not the given --params
        notes.append(f"the problem used identified ranges embedded in the certificate for {', '.join(sorted(ident))} "
                     f"(not the design file's values)")
    problems += _check_origin(cert, problem, source, notes)
    p1, holds, _ = _verify_conditions(cert, problem, source)
    p2, statuses = _verify_riccati(cert, problem, source)
    problems += p1 + p2
    problems += _verify_box(cert, problem, source, all(h is True for h in holds))
    if not problems:
        problems += _check_findings(cert, problem)
    expected = verdict_of(list(holds) + list(statuses))
    if verdict != expected:
        problems.append(f"verdict {verdict!r} does not follow from the recomputed claims ({expected!r})")
    return problems


def _against_given_design(cert: Mapping[str, Any], design_data: Mapping[str, Any], identified: Any,
                          user_design: tuple[Any, Any] | None, source: str | None) -> list[str]:
    """Compare the embedded design (and identified ranges) with the user's, before anything is built.

    ``design_file`` (for messages) is left out, user files are compared by the content hash recorded
    at certification (a copied or moved design still compares equal).  Every differing value is
    named.
    """
    from idkit.certification.sources import design_deviations

    mine, theirs, changed = _by_content(cert["design_data"], design_data, _stored_hashes(cert, source))
    if changed:
        return changed
    if not _same(theirs, mine):
        devs = design_deviations(_same_form(theirs), _same_form(mine), "the given design file")["changes"]
        listed = "; ".join(f"{d['key']} = {_short(d['certified'])} (given design file: {_short(d['design_file'])})"
                           for d in devs[:20])
        more = f"; and {len(devs) - 20} more" if len(devs) > 20 else ""
        return [f"the embedded design differs from the given design file in {len(devs)} value"
                f"{'' if len(devs) == 1 else 's'}: {listed or _first_difference(_same_form(mine), _same_form(theirs))}"
                f"{more}"]
    if user_design is not None and cert.get("scenario") != getattr(user_design[0], "NAME", None):
        return [f"scenario {cert.get('scenario')!r} is not the given design file's "
                f"{getattr(user_design[0], 'NAME', None)!r}"]
    ident_raw = cert.get("identified")
    if identified is not _NOT_GIVEN and identified and user_design is not None:
        # the user's ranges as certify keeps them (those that change the user's own problem)
        identified = effective_identified(user_design[0], user_design[1], identified)
    given = None if identified is _NOT_GIVEN or identified is None else \
        {k: [float(lo), float(hi)] for k, (lo, hi) in dict(identified).items()}
    if not _same(given, ident_raw):
        return [f"the certificate used identified ranges {sorted(ident_raw or {})} but "
                f"{'none were given (--params)' if given is None else 'the given ones are ' + str(sorted(given))}"
                f"{'' if given is None or sorted(given) != sorted(ident_raw or {}) else ' with other values'}: it "
                f"does not equal the given design"]
    return []


def _short(v: Any) -> str:
    """A stored value for a message: ``repr`` (control characters escaped), cut to 60 characters."""
    t = "(not set)" if v is None else repr(v)
    return t if len(t) <= 60 else t[:57] + "..."


#: What a ``plots`` entry may be: the bare name of a PNG that ``certify --plots`` writes.
PLOT_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]{0,199}\.png", re.ASCII)


def _check_fields(cert: Mapping[str, Any], source: str | None) -> list[str]:
    """Fields idkit does not write, the content hash, and the types of ``design``, ``plots``, ``assumptions``."""
    from idkit.certification.claims import canonical_hash

    problems: list[str] = []
    unknown = sorted(set(cert) - set(CERT_FIELDS))
    if unknown:
        problems.append(f"fields idkit does not write: {unknown[:5]}")
    integ = cert.get("integrity")
    if not isinstance(integ, dict) or integ.get("sha256") != canonical_hash(cert) or \
            integ.get("scope") != "canonical JSON of every other field" or len(integ) != 2:
        problems.append("content hash does not match (the certificate was modified)")
    _get(cert, "design", str, "", source)
    plots = cert.get("plots")
    if plots is not None and not (isinstance(plots, list) and all(isinstance(x, str) for x in plots)):
        raise _bad("field 'plots' must be a list of file names", source)
    for x in plots or []:
        if not PLOT_NAME.fullmatch(x) or ".." in x:
            raise _bad(f"plots entry {x[:60]!r} is not the bare name of a PNG (no folder, no '..', no absolute "
                       f"path): idkit certify writes only names", source)
    asm = cert.get("assumptions")
    if asm is not None and not (isinstance(asm, list) and all(isinstance(x, str) for x in asm)):
        raise _bad("field 'assumptions' must be a list of sentences", source)
    return problems


def _check_origin(cert: Mapping[str, Any], problem: Any, source: str | None, notes: list[str] | None) -> list[str]:
    """The version note, deviations, plant table, design name, scenario, point, assumptions and ``extra``."""
    from idkit.certification.claims import idkit_version
    from idkit.jsonio import to_jsonable

    problems: list[str] = []
    iv = cert.get("idkit_version")
    if not isinstance(iv, str):
        raise _bad("field 'idkit_version' must be text", source)
    if iv != idkit_version() and notes is not None:
        notes.append(f"made by idkit {iv[:40]}, re-verified by idkit {idkit_version()}")
    dd = cert["design_data"]
    problems += check_deviations(cert.get("deviations"), dd, source)
    if not _same(cert.get("plant_parameters"), dd.get("plant") if isinstance(dd, dict) else None):
        problems.append("plant_parameters are not the embedded design's plant table")
    if cert["design"] != problem.design:
        problems.append(f"design name {cert['design']!r} is not the scenario's {problem.design!r}")
    if problem.origin is not None and cert.get("scenario") != problem.origin.scenario:
        problems.append(f"scenario {cert.get('scenario')!r} is not the rebuilt problem's {problem.origin.scenario!r}")
    if not _same(cert.get("point"), {k: (v if isinstance(v, str) else float(v)) for k, v in problem.point.items()}):
        problems.append("the stored design point is not the one the embedded design gives")
    if cert.get("assumptions") != list(problem.assumptions):
        problems.append("the stored assumptions are not the ones the scenario states for this design")
    d = _close(to_jsonable(cert.get("extra")), to_jsonable(dict(problem.extra)), RTOL_CLAIM, "extra")
    if d is not None:
        problems.append(f"stored {d!r} is not what the rebuilt problem gives")
    problems += _ordered_pairs(cert.get("extra"), "extra")
    return problems


def _ordered_pairs(x: Any, where: str) -> list[str]:
    """Stored enclosures ``[lower, upper]`` (keys ending in ``_ball``) with lower > upper."""
    out: list[str] = []
    if isinstance(x, dict):
        for k, v in x.items():
            if k.endswith("_ball") and isinstance(v, list) and len(v) == 2 and all(
                    isinstance(t, (int, float)) and not isinstance(t, bool) for t in v) and not v[0] <= v[1]:
                out.append(f"{where}.{k}: stored lower end {v[0]!r} above the upper end {v[1]!r}")
            out += _ordered_pairs(v, f"{where}.{k}")
    return out


def _check_findings(cert: Mapping[str, Any], problem: Any) -> list[str]:
    """The findings are a function of the (re-checked) entries and the scenario's own sentences."""
    from idkit.certification.claims import certificate_findings
    from idkit.jsonio import to_jsonable

    want = certificate_findings(cert["conditions"], cert["riccati"], cert["gain_set"], list(problem.findings))
    got = cert.get("findings")
    if got != to_jsonable(want):
        k = next((i for i, (a, b) in enumerate(zip(got or [], want)) if a != b), min(len(got or []), len(want)))
        return [f"findings differ from the sentences recomputed from the certificate (at findings[{k}])"]
    return []


def _same_form(x: Any) -> Any:
    from idkit.jsonio import to_jsonable

    return to_jsonable(x)
