"""Certified gain boxes: the bisection proof, the box search and what bounds each face.

:func:`find_box` finds the largest box of ``box_gains`` around the design point by coordinate
ascent on the log-volume (each face pushed out by bisection); :func:`verify_box` proves every
condition on it by interval bisection (pieces as binary paths, :func:`box_leaves`);
:func:`box_faces` says what bounds each face, decided on the certified box itself.  Used by
:func:`idkit.certification.certify.certify` and re-run by :mod:`idkit.certification.verify`.
"""
from __future__ import annotations

import math
from fractions import Fraction
from typing import Any, Mapping, Sequence

from idkit.certification.conditions import Condition, check_box, exact_point

__all__ = ["Box", "box_leaves", "eval_box", "verify_box", "proved_reason", "find_box", "face_box", "box_faces",
           "face_note", "face_target", "SEARCH_SPAN", "FACE_DEPTH", "FACE_LEAVES", "BOX_METHOD", "BOX_NOTE",
           "FACE_KINDS", "NO_BOX_FAILING", "NO_BOX_FOUND"]

#: Largest distance of a face from the design point searched, relative to ``|gain|`` (:func:`find_box`).
SEARCH_SPAN = 10.0
#: Bisection depth per box gain, and piece budget, of the face checks (:func:`box_faces`).
FACE_DEPTH, FACE_LEAVES = 12, 200
#: ``gain_set.method`` and ``gain_set.note`` (fixed texts, compared by ``idkit verify``).
BOX_METHOD = ("arb ball arithmetic on a bisection tiling: per piece, monotone gains fixed at their worst end "
              "(dual-number derivative enclosures), interval evaluation over the rest")
BOX_NOTE = "the box covers the scalar conditions; Riccati equations are certified at the point"
#: What may bound a face of a certified box (``gain_set.faces[].bound_by``).
FACE_KINDS = ("condition", "pull-back margin", "search limit", "box limit", "search budget")

#: ``gain_set.reason`` when no box is searched or found.
NO_BOX_FAILING = "some condition does not hold at the design point, so no box around it"
NO_BOX_FOUND = "no box around the design point could be proved"


def _short_decimal(x: float, toward: float, digits: int = 7) -> Fraction:
    """A short decimal near ``x``, rounded towards ``toward`` (so a box only shrinks)."""
    if x == toward:
        return Fraction(repr(float(x)))
    fr = Fraction(f"{x:.{digits}g}")
    if (x > toward and fr > Fraction(x)) or (x < toward and fr < Fraction(x)):
        # step one unit in the last digit towards the point
        e = math.floor(math.log10(abs(x))) - digits + 1 if x != 0 else -digits
        step = Fraction(10) ** e
        fr = fr - step if x > toward else fr + step
    if (x > toward and fr < Fraction(toward)) or (x < toward and fr > Fraction(toward)):
        fr = Fraction(repr(float(toward)))
    return fr


# ----------------------------------------------------------------------------------------------- boxes
Box = dict[str, tuple[Fraction, Fraction]]


def box_leaves(box: Mapping[str, Sequence[Any]], order: Sequence[str], path: str) -> Box:
    """The sub-box reached by a bisection ``path`` (``'0'`` lower half, ``'1'`` upper; dimension ``depth mod d``).

    Parameters
    ----------
    box : mapping
        ``gain -> (lo, hi)`` (numbers, decimal strings or rationals, converted exactly by :class:`Fraction`).
    order : sequence of str
        Split order of the box gains: the ``k``-th character of ``path`` halves ``order[k mod d]``.
    path : str
        Binary path, ``""`` for the whole box.

    Returns
    -------
    Box
        ``gain -> (lo, hi)`` as exact rationals, for the gains of ``order``.
    """
    cur = {g: (Fraction(box[g][0]), Fraction(box[g][1])) for g in order}
    d = len(order)
    for depth, ch in enumerate(path):
        g = order[depth % d]
        lo, hi = cur[g]
        mid = (lo + hi) / 2
        cur[g] = (lo, mid) if ch == "0" else (mid, hi)
    return cur


def eval_box(conds: Sequence[Condition], point: Mapping[str, Any], sub: Box, base: Mapping[str, Any] | None = None
              ) -> tuple[bool | None, dict[str, float | None], str]:
    """All conditions on one box.

    Parameters
    ----------
    conds : sequence of Condition
        The conditions.
    point : mapping
        The design point (values of the variables not in the box).
    sub : Box
        The box, exact rationals.
    base : mapping, optional
        ``exact_point(point)`` when the caller has it.

    Returns
    -------
    (bool or None, dict, str)
        True proved / False violated at a point of the box / None; the smallest lower bound of
        the strict (``> 0``) and of the non-strict (``>= 0``) margins (None when there is no such
        condition); the id of the worst (or violated) condition.
    """
    worst: dict[str, float | None] = {"strict": None, "nonstrict": None}
    wid, state, lowest = "", True, math.inf
    if base is None:
        base = exact_point(point)
    for c in conds:
        r = check_box(c, point, sub, base)
        key = "strict" if c.strict else "nonstrict"
        prev = worst[key]
        worst[key] = r.lower if prev is None else min(prev, r.lower)
        if r.holds is False:
            return False, worst, c.id
        if not r.lower >= lowest:
            lowest, wid = r.lower, c.id
        if r.holds is None:
            state = None
            if not wid:
                wid = c.id
    return state, worst, wid


def verify_box(conds: Sequence[Condition], point: Mapping[str, Any], box: Mapping[str, Sequence[Any]],
               order: Sequence[str], *, max_depth: int = 12, max_leaves: int = 4096,
               base: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Prove every condition on ``box`` by interval bisection.

    Parameters
    ----------
    conds : sequence of Condition
    point : mapping
        Values of the variables that are not in the box.
    box : mapping
        ``gain -> (lo, hi)`` (numbers or rationals).
    order : sequence of str
        Split order of the box gains.
    max_depth, max_leaves : int
        Limits of the bisection.
    base : mapping, optional
        ``exact_point(point)`` when the caller has it.

    Returns
    -------
    dict
        ``verified`` (bool), ``leaves`` (list of ``{"path", "min_lower",
        "min_lower_nonstrict"}``: the smallest proved lower bound of the strict and of the
        non-strict margins on the piece, None when there is no such condition; informative
        only, a verifier recomputes them), ``reason`` and, on failure, ``failed_condition``,
        ``failed_path``, ``failed_box`` (the piece, exact rationals as text) and ``refuted``
        (True when a point of that piece provably violates the condition, False when the
        condition was only not proved at the depth limit).
    """
    if base is None:
        base = exact_point(point)
    leaves: list[dict[str, Any]] = []
    stack = [""]
    while stack:
        path = stack.pop()
        sub = box_leaves(box, order, path)
        state, worst, wid = eval_box(conds, point, sub, base)
        if state is True:
            leaves.append({"path": path, "min_lower": worst["strict"], "min_lower_nonstrict": worst["nonstrict"]})
            if len(leaves) > max_leaves:
                return {"verified": False, "leaves": [], "reason": f"more than {max_leaves} pieces needed",
                        "failed_condition": None, "refuted": False}
            continue
        piece = {g: [str(a), str(b)] for g, (a, b) in sub.items()}
        if state is False:
            return {"verified": False, "leaves": [], "reason": f"condition {wid} is violated at a point of the piece "
                                                                 f"{path!r}", "failed_condition": wid,
                    "failed_path": path, "failed_box": piece, "refuted": True}
        if len(path) >= max_depth:
            return {"verified": False, "leaves": [], "reason": f"condition {wid} not proved on piece {path!r} at the "
                                                               f"depth limit {max_depth}", "failed_condition": wid,
                    "failed_path": path, "failed_box": piece, "refuted": False}
        stack.append(path + "1")
        stack.append(path + "0")
    leaves.sort(key=lambda r: r["path"])
    return {"verified": True, "leaves": leaves, "reason": proved_reason(len(leaves))}


def proved_reason(n: int) -> str:
    """``"proved on 1 piece"`` / ``"proved on n pieces"``: the ``reason`` of a verified box."""
    return f"proved on {n} piece{'' if n == 1 else 's'}"


def find_box(conds: Sequence[Condition], point: Mapping[str, Any], gains: Sequence[str],
             limits: Mapping[str, tuple[float, float]] | None = None, *, search_depth: int = 12, search_leaves: int = 200,
             iterations: int = 14, shrink: float = 0.005, passes: int = 2, span: float = SEARCH_SPAN,
             faces: list[dict[str, Any]] | None = None) -> Box | None:
    """Largest box around the design point found by coordinate ascent on the log-volume.

    First the largest cube (relative to ``|gain|``) is found by bisection on its
    scale, then each of the ``2d`` faces is pushed outwards by bisection, for
    ``passes`` sweeps.  The oracle is :func:`verify_box` with depth
    ``search_depth * d`` and at most ``search_leaves`` pieces (cheap,
    conservative); when a face moves, only the conditions that read its gain
    are re-checked (the others were proved on a box that differs only in a gain
    they do not read; the final verification checks every condition again).
    Finally every face is pulled back towards the point by ``shrink`` times its
    distance, leaving a margin that keeps the final verification cheap.  Faces
    never pass ``limits`` nor ``span * |gain|`` from the point.

    Parameters
    ----------
    conds : sequence of Condition
        Conditions to prove on the whole box.
    point : mapping
        The design point: values of the box gains (the box's centre) and of every other variable.
    gains : sequence of str
        Gains spanning the box (also the split order of :func:`verify_box`).
    limits : mapping, optional
        ``gain -> (lo, hi)`` that no face may pass (e.g. ``(0, 1e3)`` for positive gains).
    search_depth : int
        Bisection depth per gain of the search oracle.
    search_leaves : int
        Piece budget of the search oracle.
    iterations : int
        Bisection steps for the cube scale and for each face.
    shrink : float
        Fraction of each face's distance to the point given back at the end.
    passes : int
        Sweeps over the ``2d`` faces.
    span : float
        Largest distance of a face from the point, relative to ``|gain|`` (1 for a zero gain).
    faces : list, optional
        Filled with one record per face (``gain``, ``side``, ``bound_by``: ``"condition"``,
        ``"search limit"``, ``"box limit"`` or ``"search budget"``, ``condition``,
        ``beyond``: the face position that failed, ``refuted``, ``witness``: the piece of
        the failing box on which a point violates the condition, when there is one).

    Returns
    -------
    Box or None
        ``gain -> (lo, hi)`` with short decimal rationals rounded towards the
        point, or None if no box (not even a tiny cube) around the point is
        provable.  The caller verifies it again with the full budget.
    """
    limits = dict(limits or {})
    base = exact_point(point)
    x = {g: float(point[g]) for g in gains}
    r = {g: abs(x[g]) if x[g] != 0 else 1.0 for g in gains}
    lim_lo = {g: float(limits.get(g, (-math.inf, math.inf))[0]) for g in gains}
    lim_hi = {g: float(limits.get(g, (-math.inf, math.inf))[1]) for g in gains}
    cap_lo = {g: max(x[g] - span * r[g], lim_lo[g]) for g in gains}
    cap_hi = {g: min(x[g] + span * r[g], lim_hi[g]) for g in gains}
    reading = {g: [c for c in conds if not c.variables or g in c.variables] for g in gains}

    def make(lo: Mapping[str, float], hi: Mapping[str, float]) -> Box:
        return {g: (_short_decimal(lo[g], x[g]), _short_decimal(hi[g], x[g])) for g in gains}

    def trial(lo: Mapping[str, float], hi: Mapping[str, float], only: str | None = None) -> dict[str, Any]:
        cs = conds if only is None else reading[only]
        return verify_box(cs, point, make(lo, hi), list(gains), max_depth=search_depth * len(gains),
                          max_leaves=search_leaves, base=base)

    def ok(lo: Mapping[str, float], hi: Mapping[str, float]) -> bool:
        return trial(lo, hi)["verified"]

    def cube(s: float) -> tuple[dict[str, float], dict[str, float]]:
        lo = {g: max(x[g] - s * r[g], cap_lo[g]) for g in gains}
        hi = {g: min(x[g] + s * r[g], cap_hi[g]) for g in gains}
        return lo, hi

    s_ok, s_bad = 0.0, span
    if ok(*cube(s_bad)):
        s_ok = s_bad
    else:
        s_try = 1e-6
        if not ok(*cube(s_try)):
            return None
        s_ok = s_try
        # geometric then arithmetic bisection
        for _ in range(iterations):
            mid = math.sqrt(s_ok * s_bad) if s_bad / s_ok > 4 else 0.5 * (s_ok + s_bad)
            if ok(*cube(mid)):
                s_ok = mid
            else:
                s_bad = mid
    lo, hi = cube(s_ok)
    why: dict[tuple[str, str], dict[str, Any]] = {}
    for _ in range(passes):
        for g in gains:
            for side in ("lo", "hi"):
                cur = lo[g] if side == "lo" else hi[g]
                cap = cap_lo[g] if side == "lo" else cap_hi[g]
                if cur == cap:
                    continue
                good, bad = cur, cap
                tr = dict(lo) if side == "lo" else dict(hi)

                def attempt(v: float) -> bool:
                    tr[g] = v
                    res = trial(tr, hi, g) if side == "lo" else trial(lo, tr, g)
                    if not res["verified"]:
                        why[(g, side)] = {"beyond": v, "condition": res.get("failed_condition"),
                                          "refuted": bool(res.get("refuted")), "witness": res.get("failed_box")}
                    return bool(res["verified"])

                if attempt(bad):
                    good = bad
                else:
                    for _ in range(iterations):
                        mid = 0.5 * (good + bad)
                        if attempt(mid):
                            good = mid
                        else:
                            bad = mid
                if side == "lo":
                    lo[g] = good
                else:
                    hi[g] = good
    if faces is not None:
        faces[:] = _search_records(gains, lo, hi, (cap_lo, cap_hi), (lim_lo, lim_hi), why, span, r)
    lo = {g: lo[g] + shrink * (x[g] - lo[g]) for g in gains}
    hi = {g: hi[g] - shrink * (hi[g] - x[g]) for g in gains}
    return make(lo, hi)


def _search_records(gains: Sequence[str], lo: Mapping[str, float], hi: Mapping[str, float],
                    caps: tuple[Mapping[str, float], Mapping[str, float]],
                    lims: tuple[Mapping[str, float], Mapping[str, float]], why: Mapping[tuple[str, str], Any],
                    span: float, r: Mapping[str, float]) -> list[dict[str, Any]]:
    """:func:`find_box`'s record of where each face's search stopped, and why (before the pull-back)."""
    cap_lo, cap_hi = caps
    lim_lo, lim_hi = lims
    out: list[dict[str, Any]] = []
    for g in gains:
        for side in ("lo", "hi"):
            cur = lo[g] if side == "lo" else hi[g]
            cap = cap_lo[g] if side == "lo" else cap_hi[g]
            lim = lim_lo[g] if side == "lo" else lim_hi[g]
            rec: dict[str, Any] = {"gain": g, "side": "lower" if side == "lo" else "upper"}
            if cur == cap:
                if cap == lim:
                    rec.update(bound_by="box limit", limit=cap, condition=None,
                               note=f"the scenario's box limit {cap:g} for {g}; no condition binds before it")
                else:
                    rec.update(bound_by="search limit", limit=cap, condition=None,
                               note=f"the search stops at {span:g} x |{g}| = {span * r[g]:g} from the design "
                                    f"point; no condition binds up to {cap:g} (the set may extend further)")
            else:
                w = why.get((g, side), {})
                if w.get("condition"):
                    rec.update(bound_by="condition", condition=w["condition"], beyond=w["beyond"],
                               refuted=w["refuted"], witness=w["witness"] if w["refuted"] else None,
                               note=(f"{w['condition']} is violated at a point of the box with this face at "
                                     f"{w['beyond']:.8g}" if w["refuted"] else
                                     f"{w['condition']} is not provable on the box with this face at "
                                     f"{w['beyond']:.8g} (search depth limit)"))
                else:
                    rec.update(bound_by="search budget", condition=None, beyond=w.get("beyond"),
                               note="the search oracle ran out of pieces beyond this face")
            out.append(rec)
    return out


def face_box(box: Mapping[str, Sequence[Any]], gain: str, side: str, beyond: Any) -> Box:
    """The box ``box`` with exactly one face, the ``side`` (``"lower"``/``"upper"``) face of ``gain``, moved to ``beyond``.

    Parameters
    ----------
    box : mapping
        ``gain -> (lo, hi)`` (converted exactly by :class:`Fraction`).
    gain : str
        The gain whose face moves.
    side : str
        ``"lower"`` or ``"upper"``.
    beyond : number, str or Fraction
        The new position of that face.
    """
    out = {g: (Fraction(v[0]), Fraction(v[1])) for g, v in box.items()}
    lo, hi = out[gain]
    out[gain] = (Fraction(beyond), hi) if side == "lower" else (lo, Fraction(beyond))
    return out


def box_faces(conds: Sequence[Condition], point: Mapping[str, Any], box: Box, gains: Sequence[str],
              limits: Mapping[str, tuple[float, float]] | None, search: Sequence[Mapping[str, Any]],
              *, span: float = SEARCH_SPAN) -> list[dict[str, Any]]:
    """What binds each face of the certified ``box``, decided on that box itself.

    For each face, the box with exactly that face moved outwards to ``beyond`` (where the search
    failed, or the search / box limit) and every other face as certified is checked with
    :func:`verify_box` (depth ``FACE_DEPTH d``, at most ``FACE_LEAVES`` pieces).  ``bound_by`` is
    ``"condition"`` when a condition fails there (``refuted`` with the ``witness`` box and the
    ``piece`` on which a point provably violates it, else not provable at that depth),
    ``"search budget"`` when the check runs out of pieces, and, when every condition is still
    proved there, ``"search limit"`` / ``"box limit"`` (``beyond`` is the limit) or
    ``"pull-back margin"`` (the face is held in only by the final 0.5 % pull-back).

    Parameters
    ----------
    conds : sequence of Condition
        Every condition of the problem.
    point : mapping
        The design point.
    box : Box
        The certified box (exact).
    gains : sequence of str
        The box gains (split order).
    limits : mapping or None
        The scenario's ``box_limits``.
    search : sequence of mapping
        :func:`find_box`'s face records (where each face's search stopped).
    span : float
        The search span of :func:`find_box`.

    Returns
    -------
    list of dict
        One record per face, gains in order, lower face first: ``gain, side, bound_by, condition,
        beyond`` (exact rational text), ``refuted``, ``witness`` (``{"box", "piece"}`` or None), ``note``.
    """
    base = exact_point(point)
    by = {(f["gain"], f["side"]): f for f in search}
    out = []
    for g in gains:
        for side in ("lower", "upper"):
            kind, bey = face_target(point, g, side, limits, span)
            srec = by.get((g, side), {})
            if srec.get("bound_by") in ("condition", "search budget") and srec.get("beyond") is not None:
                kind, bey = "pull-back margin", Fraction(repr(float(srec["beyond"])))
            moved = face_box(box, g, side, bey)
            res = verify_box(conds, point, moved, list(gains), max_depth=FACE_DEPTH * len(gains),
                             max_leaves=FACE_LEAVES, base=base)
            rec: dict[str, Any] = {"gain": g, "side": side, "beyond": str(bey), "condition": None, "refuted": False,
                                   "witness": None}
            if res["verified"]:
                rec["bound_by"] = kind
            elif res.get("failed_condition"):
                rec.update(bound_by="condition", condition=res["failed_condition"], refuted=bool(res.get("refuted")))
                if rec["refuted"]:
                    rec["witness"] = {"box": {k: [str(a), str(b)] for k, (a, b) in moved.items()},
                                      "piece": res["failed_path"]}
            else:
                rec["bound_by"] = "search budget"
            rec["note"] = face_note(rec, span)
            out.append(rec)
    return out


def face_note(rec: Mapping[str, Any], span: float = SEARCH_SPAN) -> str:
    """The sentence of a face record (:func:`box_faces`), from its ``gain, side, bound_by, condition, refuted, beyond``.

    Parameters
    ----------
    rec : mapping
        The face record.
    span : float
        The search span.
    """
    g, side, cid = rec["gain"], rec["side"], rec.get("condition")
    where = f"{g} {'>=' if side == 'lower' else '<='} {float(Fraction(rec['beyond'])):.8g}"
    kind = rec["bound_by"]
    if kind == "condition":
        if rec.get("refuted"):
            return f"{cid} is violated at a point of the certified box with this face at {where}"
        return f"{cid} is not provable on the certified box with this face at {where} (depth {FACE_DEPTH} per gain)"
    if kind == "search limit":
        return (f"every condition is still proved with this face at the search limit ({where}, {span:g} x |{g}| from "
                f"the point): the set may extend further")
    if kind == "box limit":
        return f"every condition is still proved with this face at the scenario's box limit ({where})"
    if kind == "pull-back margin":
        return (f"every condition is still proved with this face at {where} (the other faces as certified): only the "
                f"final 0.5 % pull-back holds it in")
    return f"the check of the box with this face at {where} ran out of pieces ({FACE_LEAVES})"


def face_target(point: Mapping[str, Any], gain: str, side: str, limits: Mapping[str, tuple[float, float]] | None,
                span: float = SEARCH_SPAN) -> tuple[str, Fraction]:
    """``("search limit" | "box limit", position)``: where :func:`find_box` stops a face at the latest.

    Parameters
    ----------
    point : mapping
        The design point.
    gain : str
        The box gain.
    side : str
        ``"lower"`` or ``"upper"``.
    limits : mapping or None
        The scenario's ``box_limits``.
    span : float
        Search span relative to ``|gain|`` (1 for a zero gain).
    """
    x = float(point[gain]) if not isinstance(point[gain], str) else float(Fraction(point[gain]))
    r = abs(x) if x != 0 else 1.0
    lim = (limits or {}).get(gain, (-math.inf, math.inf))
    if side == "lower":
        cap, lm = x - span * r, float(lim[0])
        return ("box limit", Fraction(repr(lm))) if lm >= cap else ("search limit", Fraction(repr(cap)))
    cap, lm = x + span * r, float(lim[1])
    return ("box limit", Fraction(repr(lm))) if lm <= cap else ("search limit", Fraction(repr(cap)))
