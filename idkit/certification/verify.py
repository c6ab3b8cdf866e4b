"""``idkit verify``: re-derive a certificate from the design embedded in it.

A certificate (:func:`idkit.certification.certify.certify`) embeds the
scenario name, the complete validated design as canonical data and the
identified ranges it used.  :func:`verify_certificate` trusts none of the
stored results.  It

1. bounds the work before any arithmetic (:func:`check_structure`): nesting
   depth, integer and string sizes, finite numbers, and every rational it
   parses (digit counts and decimal exponents) - anything absurd is a
   :class:`~idkit.errors.DataError` (exit 2);
2. rebuilds the design (``parse_design``) and the problem through the
   scenario's own ``certification(design, identified)``;
3. checks that the condition ids and Riccati equations are exactly the
   scenario's, re-evaluates every condition at the design point (ball
   arithmetic, exact inputs) and compares the stored verdicts;
4. re-derives ``A, M, Q`` of every Riccati equation from the design, recomputes
   the exact certificate of the stored rational ``P`` against them, the exact
   imaginary-axis proof and the exact ``A - B K^T`` test, and compares each
   with the stored one;
5. re-proves every condition on every stored piece of the gain box by
   interval arithmetic (:func:`idkit.certification.conditions.check_box`),
   after checking that the pieces tile the stored box exactly and that it
   contains the design point; stored ``min_lower`` bounds are not read;
   the rigorous witnesses of the box's faces are re-checked;
6. recomputes the verdict from the recomputed claims.

The SHA-256 in ``integrity`` only detects careless edits (anyone can
recompute it); it is reported, but the verification never rests on it.
"""
from __future__ import annotations

import math
import re
from fractions import Fraction
from typing import Any, Mapping, Sequence

from idkit.errors import DataError, DesignError

__all__ = ["verify_certificate", "check_structure", "parse_rational", "MAX_NESTING", "MAX_RATIONAL_DIGITS",
           "MAX_EXPONENT", "MAX_PIECES"]

#: Deepest nesting of JSON containers accepted in a certificate.
MAX_NESTING = 32
#: Most digits of a rational's numerator or denominator (or of a decimal) accepted.
MAX_RATIONAL_DIGITS = 400
#: Largest magnitude of a decimal exponent accepted (``1e999999999`` is refused).
MAX_EXPONENT = 400
#: Most pieces of a gain box re-proved.
MAX_PIECES = 100_000
_MAX_STRING = 100_000
_MAX_NODES = 5_000_000
_MAX_INT_BITS = 64

_RAT = re.compile(r"[+-]?(\d+)(?:/(\d+))?")
_DEC = re.compile(r"[+-]?(\d*)(?:\.(\d*))?(?:[eE]([+-]?\d+))?")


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
        if m.group(3) is not None and (len(m.group(3)) > 6 or abs(int(m.group(3))) > MAX_EXPONENT):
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


def _rebuild(cert: Mapping[str, Any], source: str | None) -> tuple[Any, Any, Any]:
    """``(scenario module, design, problem)`` from the embedded design."""
    from idkit.design import parse_design
    from idkit.scenario import load_scenario

    name = _get(cert, "scenario", str, "", source)
    data = _get(cert, "design_data", dict, "", source)
    ident = _identified(cert.get("identified"), source)
    from idkit.scenario import SCENARIOS

    from idkit.userfiles import looks_like_path

    if name not in SCENARIOS and (looks_like_path(name) or ".py" in name):
        raise _bad(f"scenario {name!r} is a file: idkit verify does not run code named by a certificate (only "
                   f"registered scenarios are rebuilt)", source)
    try:
        mod = load_scenario(name)
        design = parse_design(data, mod.Design, file=source, prefix="design_data")
        if not hasattr(mod, "certification"):
            raise DesignError(f"scenario {name!r} has no certification conditions")
        problem = mod.certification(design, identified=ident)
    except DesignError as exc:
        raise DataError(f"the embedded design does not validate: {exc}", file=source) from None
    return mod, design, problem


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


def _verify_conditions(cert: Mapping[str, Any], problem: Any, source: str | None) -> tuple[list[str], list[Any]]:
    from idkit.certification.conditions import check_point

    problems: list[str] = []
    stored = _get(cert, "conditions", list, "", source)
    by_id: dict[str, Mapping[str, Any]] = {}
    for i, c in enumerate(stored):
        if not isinstance(c, dict):
            raise _bad(f"conditions[{i}] is not a table", source)
        cid = _get(c, "id", str, f"conditions[{i}].", source)
        if cid in by_id:
            problems.append(f"condition {cid} is listed twice")
        by_id[cid] = c
    want = [c.id for c in problem.conditions]
    missing = [c for c in want if c not in by_id]
    extra = [c for c in by_id if c not in set(want)]
    if missing:
        problems.append(f"the scenario's conditions {missing[:5]} are missing from the certificate")
    if extra:
        problems.append(f"the certificate lists conditions {extra[:5]} that the scenario does not have")
    recomputed = []
    for c in problem.conditions:
        r = check_point(c, problem.point)
        recomputed.append(r.holds)
        s = by_id.get(c.id)
        if s is None:
            continue
        if s.get("holds") is not r.holds:
            problems.append(f"condition {c.id}: stored holds = {s.get('holds')!r} but re-evaluation at the design point "
                            f"gives {r.holds!r} (enclosure [{r.lower:.6g}, {r.upper:.6g}])")
        if s.get("strict") is not c.strict:
            problems.append(f"condition {c.id}: stored strict = {s.get('strict')!r}, the scenario's is {c.strict!r}")
        if s.get("expression") != c.expression:
            problems.append(f"condition {c.id}: stored expression differs from the scenario's")
    return problems, recomputed


def _verify_riccati(cert: Mapping[str, Any], problem: Any, source: str | None) -> tuple[list[str], list[Any]]:
    from idkit.certification.certify import (_riccati_status, closed_loop_check, exact_relative_residual,
                                             riccati_data)
    from idkit.certification.exact import fmpq_matrix, hamiltonian_axis_proof, riccati_certificate
    from idkit.errors import CertificateError

    problems: list[str] = []
    stored = _get(cert, "riccati", list, "", source)
    by_eq: dict[str, Mapping[str, Any]] = {}
    for i, e in enumerate(stored):
        if not isinstance(e, dict):
            raise _bad(f"riccati[{i}] is not a table", source)
        eq = _get(e, "equation", str, f"riccati[{i}].", source)
        if eq in by_eq:
            problems.append(f"Riccati equation {eq} is listed twice")
        by_eq[eq] = e
    want = [rp.equation for rp in problem.riccati]
    if sorted(want) != sorted(by_eq):
        problems.append(f"the certificate's Riccati equations {sorted(by_eq)} are not the scenario's {sorted(want)}")
    statuses: list[Any] = []
    for rp in problem.riccati:
        e = by_eq.get(rp.equation)
        Aq, Mq, Qq = riccati_data(rp)
        n = Aq.nrows()
        fresh: dict[str, Any] = {"equation": rp.equation, "hamiltonian_axis": hamiltonian_axis_proof(Aq, Mq, Qq),
                                 "exact": None}
        gcl = closed_loop_check(rp)
        if gcl is not None:
            fresh["gain_closed_loop"] = gcl
        if e is None:
            statuses.append(_riccati_status(fresh)[0])
            continue
        ex = e.get("exact")
        if ex is not None:
            if not isinstance(ex, dict):
                raise _bad(f"riccati {rp.equation}: 'exact' is not a table", source)
            P = _matrix(ex.get("P"), n, f"riccati {rp.equation}: exact.P", source)
            margin = parse_rational((ex.get("strict_inequality") or {}).get("margin", "0")
                                    if isinstance(ex.get("strict_inequality"), dict) else "0",
                                    f"riccati {rp.equation}: strict_inequality.margin", source)
            try:
                again = riccati_certificate(Aq, Mq, Qq, fmpq_matrix(P), margin=margin)
            except CertificateError as exc:
                problems.append(f"{rp.equation}: the stored P cannot be checked against the design's A, M, Q ({exc})")
                again = None
            if again is not None:
                fresh["exact"] = again
                fresh["exact_relative_residual"] = exact_relative_residual(again)
                if not _same(again, ex):
                    problems.append(f"{rp.equation}: the stored exact certificate is not the one recomputed from the "
                                    f"design's A, M, Q and the stored P (first difference at "
                                    f"'{_first_difference(ex, again)}')")
                if e.get("positive_definite") is True and not again["P_positive_definite"]:
                    problems.append(f"{rp.equation}: claims P > 0 but the exact check says otherwise")
        elif e.get("P") is not None:
            problems.append(f"{rp.equation}: a P is stored without its exact certificate")
        if not _same(e.get("hamiltonian_axis"), fresh["hamiltonian_axis"]):
            problems.append(f"{rp.equation}: the stored imaginary-axis proof is not the one recomputed from the design")
        if gcl is not None and e.get("gain_closed_loop") is None:
            problems.append(f"{rp.equation}: the A - B K^T check is missing (the scenario defines B and K)")
        elif gcl is not None and not _same(e.get("gain_closed_loop"), gcl):
            problems.append(f"{rp.equation}: the stored A - B K^T check is not the one recomputed from the design")
        elif gcl is None and e.get("gain_closed_loop") is not None:
            problems.append(f"{rp.equation}: an A - B K^T check is stored, but the scenario defines none")
        st, sentence = _riccati_status(fresh)
        statuses.append(st)
    return problems, statuses


def _verify_box(cert: Mapping[str, Any], problem: Any, source: str | None) -> list[str]:
    from idkit.certification.certify import _eval_box, box_leaves
    from idkit.certification.conditions import check_box, exact_point

    problems: list[str] = []
    gs = _get(cert, "gain_set", dict, "", source)
    if gs.get("verified") is not True:
        if gs.get("verified") is not False:
            raise _bad("gain_set.verified must be true or false", source)
        return problems
    gains = list(problem.box_gains)
    stored_gains = _get(gs, "gains", list, "gain_set.", source)
    if stored_gains != gains:
        problems.append(f"gain_set.gains {stored_gains} are not the scenario's box gains {gains}")
        return problems
    order = _get(gs, "split_order", list, "gain_set.", source)
    if order != gains:
        problems.append(f"gain_set.split_order {order} is not the box gains {gains}")
        return problems
    bx_raw = _get(gs, "box_exact", dict, "gain_set.", source)
    fl = _get(gs, "box", dict, "gain_set.", source)
    if sorted(bx_raw) != sorted(gains) or sorted(fl) != sorted(gains):
        problems.append("gain_set.box_exact / box do not name exactly the box gains")
        return problems
    bx: dict[str, tuple[Fraction, Fraction]] = {}
    for g in gains:
        iv = bx_raw[g]
        if not (isinstance(iv, list) and len(iv) == 2):
            raise _bad(f"gain_set.box_exact.{g} must be [lo, hi]", source)
        lo, hi = (parse_rational(v, f"gain_set.box_exact.{g}", source) for v in iv)
        bx[g] = (lo, hi)
        if not lo <= hi:
            problems.append(f"gain_set: empty interval for {g}")
        f = fl[g]
        if not (isinstance(f, list) and len(f) == 2 and f[0] == float(lo) and f[1] == float(hi)):
            problems.append(f"gain_set: float box for {g} differs from the exact box")
        pt = Fraction(problem.point[g]) if not isinstance(problem.point[g], str) else Fraction(problem.point[g])
        if not lo <= pt <= hi:
            problems.append(f"gain_set: the design point {g} = {float(pt):g} is outside the box")
    leaves = _get(gs, "leaves", list, "gain_set.", source)
    if not leaves:
        problems.append("gain_set is marked verified but stores no pieces")
        return problems
    if len(leaves) > MAX_PIECES:
        raise _bad(f"gain_set has {len(leaves)} pieces (at most {MAX_PIECES} are re-proved)", source)
    max_len = 64 * max(1, len(gains))
    paths = []
    for i, lf in enumerate(leaves):
        p = lf.get("path") if isinstance(lf, dict) else None
        if not isinstance(p, str) or set(p) - {"0", "1"} or len(p) > max_len:
            raise _bad(f"gain_set.leaves[{i}].path must be a string of 0/1 of length <= {max_len}", source)
        paths.append(p)
    if len(set(paths)) != len(paths):
        problems.append("gain_set pieces repeat")
    ps = sorted(paths)
    for a, b in zip(ps, ps[1:]):
        if b.startswith(a):
            problems.append(f"gain_set pieces overlap ({a!r} is a prefix of {b!r})")
            break
    longest = max(len(p) for p in paths)
    kraft = sum(1 << (longest - len(p)) for p in paths)
    if kraft != 1 << longest:
        problems.append(f"gain_set pieces do not tile the box (Kraft sum {Fraction(kraft, 1 << longest)})")
    if problems:
        return problems
    base = exact_point(problem.point)
    for p in paths:
        sub = box_leaves(bx, gains, p)
        state, _, wid = _eval_box(problem.conditions, problem.point, sub, base)
        if state is not True:
            problems.append(f"gain_set: condition {wid} is not proved on piece {p!r} "
                            f"({'violated at a point of it' if state is False else 'inconclusive'}; recomputed)")
            break
    faces = gs.get("faces") or []
    conds = {c.id: c for c in problem.conditions}
    if isinstance(faces, list):
        for f in faces:
            if not isinstance(f, dict) or not isinstance(f.get("witness"), dict):
                continue
            cid = f.get("condition")
            wb = f["witness"]
            if cid not in conds or sorted(wb) != sorted(gains):
                problems.append(f"gain_set.faces: a witness names an unknown condition or gains ({cid!r})")
                continue
            sub = {g: tuple(parse_rational(v, f"gain_set.faces witness {g}", source) for v in wb[g]) for g in gains}
            if check_box(conds[cid], problem.point, sub, base).holds is not False:
                problems.append(f"gain_set.faces: the witness that {cid} binds the {f.get('side')} face of "
                                f"{f.get('gain')} does not re-verify")
    return problems


def verify_certificate(cert: Any, *, design_data: Mapping[str, Any] | None = None, source: str | None = None
                       ) -> list[str]:
    """Re-derive a certificate from the design embedded in it and re-prove every claim.

    Parameters
    ----------
    cert : any
        The parsed JSON of ``cert.json``.
    design_data : mapping, optional
        Canonical design data (``design_to_dict`` of a validated design) that the
        embedded design must equal (``idkit verify --design FILE``).
    source : str, optional
        File name for messages.

    Returns
    -------
    list of str
        Reasons the certificate does not verify; empty when it does.

    Raises
    ------
    DataError
        The certificate is malformed: not a JSON object, absurd sizes
        (:func:`check_structure`, :func:`parse_rational`), wrong types, or an
        embedded design that does not validate (exit code 2).
    """
    from idkit.certification.certify import CERT_VERSION, canonical_hash

    if not isinstance(cert, dict):
        raise _bad("not a JSON object", source)
    check_structure(cert, source)
    version = cert.get("version")
    if version != CERT_VERSION or cert.get("design_data") is None:
        return [f"certificate version {version!r} does not embed its design (needs version {CERT_VERSION}): it cannot "
                f"be re-derived; certify the design again"]
    problems: list[str] = []
    integ = cert.get("integrity")
    if not isinstance(integ, dict) or integ.get("sha256") != canonical_hash(cert):
        problems.append("content hash does not match (the certificate was modified)")
    verdict = _get(cert, "verdict", str, "", source)
    _get(cert, "design", str, "", source)
    _mod, _design, problem = _rebuild(cert, source)
    if design_data is not None and not _same(design_data, cert["design_data"]):
        problems.append(f"the embedded design differs from the given design file (first difference at "
                        f"'{_first_difference(_same_form(cert['design_data']), _same_form(design_data))}')")
    dd = cert["design_data"]
    if not _same(cert.get("plant_parameters"), dd.get("plant") if isinstance(dd, dict) else None):
        problems.append("plant_parameters are not the embedded design's plant table")
    if cert["design"] != problem.design:
        problems.append(f"design name {cert['design']!r} is not the scenario's {problem.design!r}")
    if not _same(cert.get("point"), {k: (v if isinstance(v, str) else float(v)) for k, v in problem.point.items()}):
        problems.append("the stored design point is not the one the embedded design gives")
    p1, holds = _verify_conditions(cert, problem, source)
    p2, statuses = _verify_riccati(cert, problem, source)
    problems += p1 + p2
    problems += _verify_box(cert, problem, source)
    states = list(holds) + list(statuses)
    if any(s is False for s in states):
        expected = "refuted"
    elif states and all(s is True for s in states):
        expected = "certified"
    else:
        expected = "inconclusive"
    if verdict != expected:
        problems.append(f"verdict {verdict!r} does not follow from the recomputed claims ({expected!r})")
    return problems


def _same_form(x: Any) -> Any:
    from idkit.jsonio import to_jsonable

    return to_jsonable(x)
