"""The claims of a certificate other than the box: Riccati entries, their status, the findings, the hash.

Each function here is a function of the problem or of the stored entries alone, so
:func:`idkit.certification.certify.certify` writes with them and
:mod:`idkit.certification.verify` recomputes with them.
"""
from __future__ import annotations

import hashlib
import json
import math
from fractions import Fraction
from typing import Any, Mapping, Sequence

import numpy as np

from idkit.certification.boxes import Box, proved_reason
from idkit.certification.problem import RiccatiProblem
from idkit.jsonio import to_jsonable

__all__ = ["CERT_VERSION", "canonical_hash", "RICCATI_RTOL", "riccati_data", "exact_relative_residual",
           "closed_loop_check", "riccati_entry", "riccati_status", "verdict_of", "idkit_version",
           "certificate_findings"]

CERT_VERSION = 2


def canonical_hash(cert: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON (sorted keys, no spaces) of ``cert`` without its ``integrity`` field."""
    body = {k: v for k, v in cert.items() if k != "integrity"}
    text = json.dumps(to_jsonable(body), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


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


def riccati_entry(rp: RiccatiProblem, *, lmi: bool) -> dict[str, Any]:
    """The ``riccati`` entry of one equation: the float solve, the exact certificate of the rounded ``P``,
    the exact imaginary-axis proof, the ``A - B K^T`` test and (``lmi``) the LMI form."""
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


def riccati_status(entry: Mapping[str, Any]) -> tuple[bool | None, str]:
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


def verdict_of(states: Sequence[bool | None]) -> str:
    """``refuted`` when a claim is disproved, ``certified`` when every claim is proved, else ``inconclusive``.

    Parameters
    ----------
    states : sequence of bool or None
        The ``holds`` of every condition and the status of every Riccati equation (:func:`riccati_status`).
    """
    if any(s is False for s in states):
        return "refuted"
    if states and all(s is True for s in states):
        return "certified"
    return "inconclusive"


def idkit_version() -> str:
    """The running idkit's version (recorded as ``idkit_version``)."""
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


def _g(x: Any) -> str:
    """A stored number for a finding; a non-finite one (stored as JSON null) reads ``nan`` as when it was computed."""
    return format(x, ".6g") if isinstance(x, (int, float)) and not isinstance(x, bool) else "nan"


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
                            f"{_g(d['value'])} (rigorous enclosure [{_g(d['lower'])}, {_g(d['upper'])}]).")
        elif d["holds"] is None:
            findings.append(f"Condition {d['id']} ({d['expression']}) could not be decided at the design point: "
                            f"margin {_g(d['value'])}, enclosure [{_g(d['lower'])}, {_g(d['upper'])}] contains 0.")
    for e in ric_out:
        st, sentence = riccati_status(e)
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
