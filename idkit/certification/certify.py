"""The certification engine: point checks, Riccati certificates, certified gain boxes, re-checkable cert.json.

:func:`certify` turns a scenario's :class:`~idkit.certification.problem.CertificationProblem`
into the content of ``cert.json``:

* ``conditions``: every paper condition at the design point, float value and
  rigorous arb verdict (:func:`idkit.certification.conditions.check_point`);
* ``riccati``: each Riccati-like equation solved by :func:`idkit.certification.riccati.solve_riccati`
  with its independent checks, an exact certificate of the rounded ``P``
  (:func:`idkit.certification.exact.riccati_certificate`), an exact proof of imaginary-axis
  Hamiltonian eigenvalues when there are some
  (:func:`idkit.certification.exact.hamiltonian_axis_proof`), and the LMI form
  (:func:`idkit.certification.lmi.solve_lmi`);
* ``gain_set``: the largest box of ``box_gains`` around the design point found
  by coordinate ascent on the log-volume (each face pushed out by bisection),
  verified by interval bisection: the box is split (midpoints, dimension
  ``depth mod d``) until :func:`idkit.certification.conditions.check_box` proves every
  condition on every piece (``check_box`` fixes the gains in which a margin is
  provably monotone at their worst end, so most boxes need one piece).  The
  pieces are stored as binary paths so a verifier can rebuild them exactly and
  check that they tile the box (prefix-free code with Kraft sum exactly 1);
  ``faces`` says what bounds each face, decided on the certified box itself
  (:func:`box_faces`: that face moved outwards, the others as certified: a
  condition with its witness, the pull-back margin, the search limit, the
  scenario's box limit);
* ``verdict``: ``certified`` (every condition proved, every Riccati equation
  has an exactly verified positive-definite stabilising solution, every
  closed-loop matrix exactly Hurwitz), ``refuted`` (a condition is disproved
  rigorously, or a Riccati equation provably has no stabilising solution, or
  its stabilising solution is not positive definite), else ``inconclusive``;
* ``scenario``, ``design_data``, ``plant_parameters``, ``identified``,
  ``idkit_version``: what the certificate was derived from;
* ``findings``: plain sentences;
* ``integrity``: SHA-256 of the canonical JSON of everything else.

:func:`verify_certificate` (:mod:`idkit.certification.verify`) rebuilds the
problem from the embedded design and re-proves every claim; the hash only
detects careless edits (anyone can recompute it).
"""
from __future__ import annotations

import hashlib
import json
import math
from fractions import Fraction
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from idkit.certification.problem import CertificationProblem, RiccatiProblem
from idkit.certification.conditions import Condition, FLOAT, check_box, check_point, exact_point
from idkit.errors import CertificateError
from idkit.jsonio import to_jsonable

__all__ = ["certify", "verify_certificate", "verify_box", "find_box", "box_leaves", "box_faces", "face_box", "face_target", "face_note",
           "plot_slices", "riccati_data", "exact_relative_residual", "closed_loop_check", "certificate_findings",
           "proved_reason", "RICCATI_RTOL", "NO_BOX_FAILING", "NO_BOX_FOUND", "canonical_hash", "CERT_VERSION", "SEARCH_SPAN", "FACE_DEPTH",
           "FACE_LEAVES", "BOX_METHOD", "BOX_NOTE", "FACE_KINDS"]

CERT_VERSION = 2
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


# ----------------------------------------------------------------------------------------------- helpers
def canonical_hash(cert: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON (sorted keys, no spaces) of ``cert`` without its ``integrity`` field."""
    body = {k: v for k, v in cert.items() if k != "integrity"}
    text = json.dumps(to_jsonable(body), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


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


def _eval_box(conds: Sequence[Condition], point: Mapping[str, Any], sub: Box, base: Mapping[str, Any] | None = None
              ) -> tuple[bool | None, dict[str, float | None], str]:
    """All conditions on one box.

    Returns (True proved / False violated at a point of the box / None), the smallest lower
    bound of the strict (``> 0``) and of the non-strict (``>= 0``) margins (None when there
    is no such condition), and the id of the worst (or violated) condition.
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
        state, worst, wid = _eval_box(conds, point, sub, base)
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
        faces.clear()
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
                faces.append(rec)
    lo = {g: lo[g] + shrink * (x[g] - lo[g]) for g in gains}
    hi = {g: hi[g] - shrink * (hi[g] - x[g]) for g in gains}
    return make(lo, hi)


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


# ----------------------------------------------------------------------------------------------- riccati
#: Largest exact relative residual ``||R||_F / (||A^T P||_F + ||P A||_F + ||P M P||_F + ||Q||_F)`` of a
#: rounded ``P`` accepted as a solution of the Riccati equation.
RICCATI_RTOL = 1e-8


def riccati_data(rp: RiccatiProblem) -> tuple[Any, Any, Any]:
    """The exact rational ``A, M, Q`` of a Riccati problem (shortest round-trip decimals; ``M``, ``Q`` symmetrised)."""
    from idkit.certification.exact import rationalize

    return rationalize(rp.A), rationalize(rp.M, symmetric=True), rationalize(rp.Q, symmetric=True)


def exact_relative_residual(exact: Mapping[str, Any]) -> float:
    """Relative residual of an exact Riccati certificate, from its rational ``A, M, Q, P`` and exact ``||R||_F^2``."""
    from idkit.certification.exact import to_fraction

    A, M, Q, P = (np.array([[float(to_fraction(v)) for v in row] for row in exact[k]], dtype=float)
                  for k in ("A", "M", "Q", "P"))
    scale = sum(float(np.linalg.norm(X)) for X in (A.T @ P, P @ A, P @ M @ P, Q))
    r = math.sqrt(float(to_fraction(exact["residual_frobenius2"])))
    return r / scale if scale > 0 else (0.0 if r == 0 else math.inf)


def closed_loop_check(rp: RiccatiProblem) -> dict[str, Any] | None:
    """Exact Routh-Hurwitz test of ``A - B K^T`` when the problem names ``B`` and ``K`` (else None)."""
    from idkit.certification.exact import exact_hurwitz, rationalize

    if rp.closed_loop_B is None or rp.closed_loop_K is None:
        return None
    A = np.atleast_2d(np.asarray(rp.A, float))
    B = np.asarray(rp.closed_loop_B, float).reshape(A.shape[0], -1)
    K = np.asarray(rp.closed_loop_K, float).reshape(A.shape[0], -1)
    Acl = A - B @ K.T
    ex = exact_hurwitz(rationalize(Acl))
    ex["matrix"] = "A - B K^T"
    ex["data"] = [[str(Fraction(repr(float(v)))) for v in row] for row in Acl.tolist()]
    ex["eigenvalues"] = [[float(z.real), float(z.imag)] for z in np.linalg.eigvals(Acl)]
    return ex


def _riccati_entry(rp: RiccatiProblem, *, lmi: bool) -> dict[str, Any]:
    from idkit.certification.exact import hamiltonian_axis_proof, riccati_certificate
    from idkit.certification.riccati import solve_riccati

    sol = solve_riccati(rp)
    entry: dict[str, Any] = {
        "equation": rp.equation, "description": rp.description, "solution_exists": sol.exists,
        "positive_definite": sol.positive_definite, "stabilizing": sol.stabilizing,
        "residual": sol.residual, "relative_residual": sol.relative_residual, "reason": sol.reason,
        "P": None if sol.P is None else sol.P.tolist(), "solver": sol.to_dict(),
    }
    Aq, Mq, Qq = riccati_data(rp)
    entry["hamiltonian_axis"] = hamiltonian_axis_proof(Aq, Mq, Qq)
    if sol.P is not None:
        entry["exact"] = riccati_certificate(Aq, Mq, Qq, np.asarray(sol.P, float))
        entry["exact_relative_residual"] = exact_relative_residual(entry["exact"])
        # the stored float P is the rounded rational one
        entry["P"] = [[float(Fraction(v)) for v in row] for row in entry["exact"]["P"]]
    else:
        entry["exact"] = None
    gcl = closed_loop_check(rp)
    if gcl is not None:
        entry["gain_closed_loop"] = gcl
    if lmi:
        from idkit.certification.lmi import solve_lmi

        try:
            entry["lmi"] = solve_lmi(rp).to_dict()
        except Exception as exc:  # noqa: BLE001 - the LMI is informative; report and carry on
            entry["lmi"] = {"feasible": False, "notes": [f"LMI could not be solved: {exc}"]}
    return entry


def _riccati_status(entry: Mapping[str, Any]) -> tuple[bool | None, str]:
    """(True certified / False refuted / None inconclusive, sentence), from the exact claims only.

    The float solver's flags are not read: a rounded ``P`` counts as a solution when its exact
    relative residual is at most :data:`RICCATI_RTOL`, it is proved positive definite and
    ``A + M P`` is proved Hurwitz.
    """
    eq = entry.get("equation", "?")
    ex = entry.get("exact")
    axis = entry.get("hamiltonian_axis") or {}
    gcl = entry.get("gain_closed_loop")
    if gcl is not None and gcl.get("hurwitz") is False:
        return False, f"{eq}: A - B K^T is not Hurwitz (exact Routh-Hurwitz test)"
    if axis.get("on_axis"):
        return False, (f"{eq}: the Hamiltonian has eigenvalues on the imaginary axis (proved exactly), so no "
                       f"stabilising solution exists")
    if ex is None:
        return None, f"{eq}: no solution found ({entry.get('reason')}), but no exact proof of non-existence"
    rres = entry.get("exact_relative_residual")
    if not isinstance(rres, (int, float)) or not rres <= RICCATI_RTOL:
        return None, f"{eq}: the rounded P is not a solution (exact relative residual {rres}, above {RICCATI_RTOL:g})"
    if not ex.get("closed_loop", {}).get("hurwitz"):
        return None, f"{eq}: A + M P is not proved Hurwitz for the rounded P"
    if not ex.get("P_positive_definite"):
        return False, (f"{eq}: the stabilising solution (unique) is not positive definite (exact LDL^T of the "
                       f"rounded P has a non-positive pivot)")
    return True, (f"{eq}: stabilising solution with P > 0 (exact), exact relative residual {rres:.3g}, "
                  f"A + M P Hurwitz (exact)")


def _verdict(conditions: Sequence[Mapping[str, Any]], riccati: Sequence[Mapping[str, Any]]) -> str:
    states = [c.get("holds") for c in conditions] + [_riccati_status(r)[0] for r in riccati]
    if any(s is False for s in states):
        return "refuted"
    if states and all(s is True for s in states):
        return "certified"
    return "inconclusive"


def _idkit_version() -> str:
    from idkit import __version__

    return __version__


def _face_sentence(faces: Sequence[Mapping[str, Any]], box: Box) -> str:
    parts = []
    for f in faces:
        g, side = f["gain"], f["side"]
        v = box[g][0] if side == "lower" else box[g][1]
        what = (f"{f['condition']}" + ("" if f.get("refuted") else ", not provable beyond")
                if f["bound_by"] == "condition" else f["bound_by"])
        parts.append(f"{g} {'>=' if side == 'lower' else '<='} {float(v):.6g} ({what})")
    return "Faces of the box and what bounds them: " + "; ".join(parts) + "."


#: ``gain_set.reason`` when no box is searched or found.
NO_BOX_FAILING = "some condition does not hold at the design point, so no box around it"
NO_BOX_FOUND = "no box around the design point could be proved"


def certificate_findings(conds_out: Sequence[Mapping[str, Any]], ric_out: Sequence[Mapping[str, Any]],
                         gain_set: Mapping[str, Any], problem_findings: Sequence[str]) -> list[str]:
    """The ``findings`` sentences of a certificate, from its condition, Riccati and box entries.

    A function of the stored entries alone, so ``idkit verify`` recomputes the sentences from
    the (re-checked) entries and compares them.

    Parameters
    ----------
    conds_out : sequence of mapping
        The ``conditions`` entries.
    ric_out : sequence of mapping
        The ``riccati`` entries.
    gain_set : mapping
        The ``gain_set`` entry.
    problem_findings : sequence of str
        The scenario's own sentences (``CertificationProblem.findings``).
    """
    findings: list[str] = []
    for d in conds_out:
        if d["holds"] is False:
            findings.append(f"Condition {d['id']} ({d['expression']}) fails at the design point: margin "
                            f"{d['value']:.6g} (rigorous enclosure [{d['lower']:.6g}, {d['upper']:.6g}]).")
        elif d["holds"] is None:
            findings.append(f"Condition {d['id']} ({d['expression']}) could not be decided at the design point: "
                            f"margin {d['value']:.6g}, enclosure [{d['lower']:.6g}, {d['upper']:.6g}] contains 0.")
    for e in ric_out:
        st, sentence = _riccati_status(e)
        if st is not True:
            findings.append(sentence + ".")
        lm = e.get("lmi") or {}
        if lm.get("feasible") and lm.get("bounds_nothing"):
            findings.append(f"{e['equation']}: the LMI form (Riccati inequality with P > 0) is feasible, but Q is not "
                            f"positive definite, so it bounds nothing.")
    if gain_set.get("verified") is True:
        found = {g: (Fraction(lo), Fraction(hi)) for g, (lo, hi) in gain_set["box_exact"].items()}
        widths = ", ".join(f"{g} in [{float(lo):.6g}, {float(hi):.6g}]" for g, (lo, hi) in found.items())
        n = len(gain_set["leaves"])
        findings.append(f"Every condition holds on the box {widths} ({proved_reason(n)}; bounds rounded to 6 "
                        f"digits here, exact in gain_set.box_exact).")
        findings.append(_face_sentence(gain_set.get("faces") or [], found))
    findings.extend(problem_findings)
    return findings


# ----------------------------------------------------------------------------------------------- certify
def certify(problem: CertificationProblem, *, box: bool = True, max_depth: int | None = None, max_leaves: int = 4096,
            lmi: bool = True, plot_dir: str | Path | None = None) -> dict[str, Any]:
    """Certify one design: the content of ``cert.json``.

    Parameters
    ----------
    problem : CertificationProblem
        From the scenario's ``certification(design, identified)``; its ``origin``
        (scenario, design, identified ranges) is embedded so that
        :func:`idkit.certification.verify.verify_certificate` can rebuild it.
    box : bool
        Search and verify a gain box (needs ``problem.box_gains``).
    max_depth, max_leaves : int
        Limits of the final bisection verification (default depth ``16 d``
        for ``d`` box gains).
    lmi : bool
        Also solve the LMI form of each Riccati equation.
    plot_dir : path, optional
        Write 2-D slice plots (PNG) there.

    Returns
    -------
    dict
        ``version, idkit_version, scenario, design_data, plant_parameters, identified,
        design, verdict, conditions, riccati, gain_set, findings, extra, point, integrity``
        (see the module docstring).
    """
    point = dict(problem.point)
    conds_out = []
    for c in problem.conditions:
        d = check_point(c, point).to_dict()
        d.update({"strict": c.strict, "source": c.source})
        conds_out.append(d)
    ric_out = [_riccati_entry(rp, lmi=lmi) for rp in problem.riccati]
    gain_set: dict[str, Any] = {"gains": list(problem.box_gains), "box": None, "verified": False}
    all_hold = all(c["holds"] is True for c in conds_out)
    if box and problem.box_gains:
        if not all_hold:
            gain_set["reason"] = NO_BOX_FAILING
        else:
            search: list[dict[str, Any]] = []
            found = find_box(problem.conditions, point, list(problem.box_gains), problem.box_limits, faces=search)
            if max_depth is None:
                max_depth = 16 * len(problem.box_gains)
            if found is None:
                gain_set["reason"] = NO_BOX_FOUND
            else:
                vb = verify_box(problem.conditions, point, found, list(problem.box_gains), max_depth=max_depth,
                                max_leaves=max_leaves)
                faces = (box_faces(problem.conditions, point, found, list(problem.box_gains), problem.box_limits,
                                   search) if vb["verified"] else [])
                gain_set.update({
                    "box": {g: [float(lo), float(hi)] for g, (lo, hi) in found.items()},
                    "box_exact": {g: [str(lo), str(hi)] for g, (lo, hi) in found.items()},
                    "verified": vb["verified"], "reason": vb["reason"], "split_order": list(problem.box_gains),
                    "leaves": vb["leaves"], "max_depth": max_depth,
                    "faces": faces, "method": BOX_METHOD, "note": BOX_NOTE,
                })
    findings = certificate_findings(conds_out, ric_out, gain_set, problem.findings)
    origin = problem.origin
    cert: dict[str, Any] = {
        "version": CERT_VERSION, "idkit_version": _idkit_version(), "design": problem.design,
        "scenario": origin.scenario if origin else None,
        "design_data": origin.design if origin else None,
        "plant_parameters": (origin.design.get("plant") if origin and isinstance(origin.design, Mapping) else None),
        "identified": ({k: [lo, hi] for k, (lo, hi) in origin.identified.items()}
                       if origin and origin.identified is not None else None),
        "verdict": _verdict(conds_out, ric_out),
        "point": {k: (v if isinstance(v, str) else float(v)) for k, v in point.items()},
        "conditions": conds_out, "riccati": ric_out, "gain_set": gain_set, "findings": findings,
        "extra": dict(problem.extra),
    }
    if origin is not None and isinstance(origin.design, Mapping):
        from idkit.certification.verify import user_file_hashes

        # the user files (plant, scenario, result, CSV) by content: verify --design compares these, not paths
        cert["user_file_sha256"] = user_file_hashes(to_jsonable(origin.design))
    if plot_dir is not None and problem.box_gains:
        cert["plots"] = plot_slices(problem, gain_set.get("box"), plot_dir)
    cert = to_jsonable(cert)
    cert["integrity"] = {"sha256": canonical_hash(cert), "scope": "canonical JSON of every other field"}
    return cert


# ----------------------------------------------------------------------------------------------- verify
def verify_certificate(cert: Mapping[str, Any], *, design_data: Mapping[str, Any] | None = None,
                       source: str | None = None, **kwargs: Any) -> list[str]:
    """Re-derive a certificate from its embedded design (see :func:`idkit.certification.verify.verify_certificate`).

    Parameters
    ----------
    cert : mapping
        The parsed certificate.
    design_data : mapping, optional
        Canonical design data the embedded design must equal (compared before anything is built).
    source : str, optional
        File name for error messages.
    **kwargs
        ``identified``, ``user_design``, ``notes`` of :func:`idkit.certification.verify.verify_certificate`.
    """
    from idkit.certification.verify import verify_certificate as _verify

    return _verify(cert, design_data=design_data, source=source, **kwargs)


# ----------------------------------------------------------------------------------------------- plots
def plot_slices(problem: CertificationProblem, box: Mapping[str, Sequence[float]] | None, out_dir: str | Path,
                *, n_grid: int = 120, max_pairs: int = 6) -> list[str]:
    """2-D slices of the feasible region (float margins) for pairs of box gains, with the point and the box.

    Each slice varies two gains, the others fixed at the design point, and is
    drawn by :func:`idkit.reporting.slices.plot_gain_slices` (log axes for
    positive gains, the failing conditions named in each infeasible region).

    Parameters
    ----------
    problem : CertificationProblem
        Its conditions, design point and ``box_gains`` (the pairs are taken in that order).
    box : mapping or None
        The certified box ``gain -> (lo, hi)`` drawn as a rectangle, or None.
    out_dir : path
        Directory for the PNG files (created if missing).
    n_grid : int
        Grid points per axis of each slice.
    max_pairs : int
        At most this many gain pairs are drawn.

    Returns
    -------
    list of str
        The PNG paths written (``<design>_slice_<a>_<b>.png``).
    """
    from idkit.reporting.slices import plot_gain_slices  # drawing lives in reporting (log axes, failing conditions)

    return plot_gain_slices(problem, box, out_dir, n_grid=n_grid, max_pairs=max_pairs)
