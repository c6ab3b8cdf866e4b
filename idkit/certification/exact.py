"""Exact rational checks of definiteness, Riccati residuals and Hurwitz stability (python-flint).

Everything here works on rational matrices (``flint.fmpq_mat``) and returns
plain data: rationals as strings ``"p/q"`` that anyone can re-check with any
exact arithmetic package.

* :func:`rationalize` rounds a float matrix to rationals: each entry is taken
  at the shortest decimal that round-trips the float (``0.1 -> 1/10``), and
  symmetric matrices are symmetrised from their upper triangle.
* :func:`exact_positive_definite`: symmetric ``S`` is positive definite iff
  every pivot of its LDL^T factorisation without pivoting is positive
  (equivalently, by Sylvester's criterion, every leading principal minor is
  positive; the k-th minor is the product of the first k pivots).
* :func:`exact_hurwitz`: the exact characteristic polynomial, then the Routh
  array: all roots have negative real part iff every first-column entry is
  positive (leading coefficient made positive); a zero entry means the
  polynomial is not Hurwitz.
* :func:`riccati_certificate`: for a rounded ``P`` it proves ``P > 0``,
  computes the exact residual ``R = A^T P + P A + P M P + Q``, an exact
  rational bound ``r >= ||R||_F >= ||R||_2``, hence the exact Riccati
  inequality ``A^T P + P A + P M P + (Q - r I) <= 0``, and whether the strict
  inequality ``A^T P + P A + P M P + Q < 0`` itself holds.

What it proves: statements about the rational ``P`` stored in the
certificate and the rational data ``A, M, Q`` stored beside it.  What it does
not prove: that an exact solution of the Riccati *equation* exists nearby
(that would need a Newton-Kantorovich argument), or anything about data
other than the stored rationals.
"""
from __future__ import annotations

from fractions import Fraction
from typing import Any

import flint
import numpy as np

from idkit.errors import CertificateError

__all__ = ["to_fraction", "rationalize", "fmpq_matrix", "matrix_strings", "ldl_pivots", "exact_positive_definite",
           "exact_hurwitz", "riccati_residual_exact", "riccati_certificate", "check_riccati_certificate",
           "frobenius_bound", "hamiltonian_axis_proof"]


def to_fraction(x: Any) -> Fraction:
    """Exact rational from a float (shortest round-trip decimal), int, str ``"p/q"``/decimal, Fraction or fmpq."""
    if isinstance(x, Fraction):
        return x
    if isinstance(x, flint.fmpq):
        return Fraction(int(x.p), int(x.q))
    if isinstance(x, (int, np.integer)):
        return Fraction(int(x))
    if isinstance(x, str):
        try:
            return Fraction(x.strip())
        except (ValueError, ZeroDivisionError) as exc:
            raise CertificateError(f"not a rational number: {x!r}") from exc
    xf = float(x)
    if not np.isfinite(xf):
        raise CertificateError(f"cannot rationalise a non-finite number {xf!r}")
    return Fraction(repr(xf))


def _fq(fr: Fraction) -> flint.fmpq:
    return flint.fmpq(fr.numerator, fr.denominator)


def fmpq_matrix(X: Any) -> flint.fmpq_mat:
    """A ``flint.fmpq_mat`` from a nested list / ndarray of numbers or rational strings."""
    if isinstance(X, flint.fmpq_mat):
        return X
    rows = [list(r) for r in (X.tolist() if isinstance(X, np.ndarray) else X)]
    if not rows or any(len(r) != len(rows[0]) for r in rows):
        raise CertificateError("matrix rows have unequal lengths or the matrix is empty")
    return flint.fmpq_mat(len(rows), len(rows[0]), [_fq(to_fraction(v)) for r in rows for v in r])


def matrix_strings(X: flint.fmpq_mat) -> list[list[str]]:
    """Rational entries as ``"p/q"`` strings (integers as ``"p"``)."""
    return [[str(X[i, j]) for j in range(X.ncols())] for i in range(X.nrows())]


def rationalize(X: Any, *, symmetric: bool = False) -> flint.fmpq_mat:
    """Round a float matrix to rationals (shortest round-trip decimals), optionally symmetrising.

    With ``symmetric=True`` entry ``(j, i)`` is set to entry ``(i, j)`` for
    ``i < j``, so the result is exactly symmetric.
    """
    A = np.atleast_2d(np.asarray(X, dtype=float))
    n, m = A.shape
    if not np.all(np.isfinite(A)):
        bad = A[~np.isfinite(A)][0]
        raise CertificateError(f"cannot rationalise a non-finite number {float(bad)!r}")
    rows = [[_float_fmpq(v) for v in row] for row in A.tolist()]
    if symmetric:
        if n != m:
            raise CertificateError("cannot symmetrise a non-square matrix")
        for i in range(n):
            for j in range(i):
                rows[i][j] = rows[j][i]
    return flint.fmpq_mat(n, m, [v for r in rows for v in r])


def _float_fmpq(x: float) -> flint.fmpq:
    """The shortest round-trip decimal of a finite float as an exact ``fmpq`` (what ``Fraction(repr(x))`` gives)."""
    mant, _, exp = repr(x).partition("e")
    whole, _, frac = mant.partition(".")
    e = (int(exp) if exp else 0) - len(frac)
    digits = int(whole + frac)
    return flint.fmpq(digits * 10**e) if e >= 0 else flint.fmpq(digits, 10**-e)


def _is_symmetric(S: flint.fmpq_mat) -> bool:
    return S.nrows() == S.ncols() and all(S[i, j] == S[j, i] for i in range(S.nrows()) for j in range(i))


def ldl_pivots(S: flint.fmpq_mat) -> list[flint.fmpq]:
    """Pivots ``d_1..d_k`` of the exact LDL^T elimination of symmetric ``S`` (stops after the first pivot <= 0)."""
    n = S.nrows()
    W = [[S[i, j] for j in range(n)] for i in range(n)]
    piv: list[flint.fmpq] = []
    for k in range(n):
        d = W[k][k]
        piv.append(d)
        if d <= 0:
            break
        for i in range(k + 1, n):
            f = W[i][k] / d
            if f == 0:
                continue
            rowk = W[k]
            rowi = W[i]
            for j in range(k + 1, n):
                rowi[j] -= f * rowk[j]
    return piv


def exact_positive_definite(S: Any) -> dict[str, Any]:
    """Exact test of ``S > 0`` for a symmetric rational matrix.

    Returns
    -------
    dict
        ``positive_definite`` (bool), ``pivots`` (LDL^T pivots as strings, up
        to the first non-positive one), ``failed_at`` (index of the first
        non-positive pivot or None), ``method``.
    """
    Sq = fmpq_matrix(S)
    if not _is_symmetric(Sq):
        raise CertificateError("positive-definiteness test needs an exactly symmetric matrix")
    piv = ldl_pivots(Sq)
    bad = next((k for k, d in enumerate(piv) if d <= 0), None)
    return {"positive_definite": bad is None, "pivots": [str(d) for d in piv], "failed_at": bad,
            "method": "exact LDL^T over the rationals (Sylvester: leading minors are pivot products)"}


def _charpoly_coeffs(X: flint.fmpq_mat) -> list[flint.fmpq]:
    """Coefficients of det(sI - X), highest degree first."""
    p = X.charpoly()
    c = [p[i] for i in range(p.degree() + 1)]  # lowest first
    return c[::-1]


def exact_hurwitz(X: Any) -> dict[str, Any]:
    """Exact Routh-Hurwitz test of a rational square matrix.

    Returns
    -------
    dict
        ``hurwitz`` (bool), ``charpoly`` (coefficients of ``det(sI - X)``,
        highest degree first, as strings), ``routh_first_column`` (strings, up
        to the first non-positive entry), ``method``.
    """
    Xq = fmpq_matrix(X)
    if Xq.nrows() != Xq.ncols():
        raise CertificateError("Hurwitz test needs a square matrix")
    c = _charpoly_coeffs(Xq)
    n = len(c) - 1
    width = n // 2 + 2
    zero = flint.fmpq(0)

    def pad(r: list[flint.fmpq]) -> list[flint.fmpq]:
        return list(r) + [zero] * (width - len(r))

    rows = [pad(c[0::2]), pad(c[1::2])]
    first = [rows[0][0], rows[1][0]]
    ok = first[0] > 0 and first[1] > 0
    while ok and len(rows) < n + 1:
        p2, p1 = rows[-2], rows[-1]
        new = pad([(p1[0] * p2[j + 1] - p2[0] * p1[j + 1]) / p1[0] for j in range(width - 1)])
        rows.append(new)
        first.append(new[0])
        ok = new[0] > 0
    ok = bool(ok and len(first) >= n + 1)
    return {"hurwitz": ok, "charpoly": [str(v) for v in c], "routh_first_column": [str(v) for v in first[:n + 1]],
            "method": "exact characteristic polynomial and Routh array over the rationals"}


def riccati_residual_exact(A: Any, M: Any, Q: Any, P: Any) -> flint.fmpq_mat:
    """Exact ``A^T P + P A + P M P + Q`` over the rationals."""
    Aq, Mq, Qq, Pq = (fmpq_matrix(X) for X in (A, M, Q, P))
    return Aq.transpose() * Pq + Pq * Aq + Pq * Mq * Pq + Qq


def frobenius_bound(R: flint.fmpq_mat) -> tuple[flint.fmpq, Fraction]:
    """``(||R||_F^2 exactly, r)`` with ``r`` a short rational such that ``r^2 >= ||R||_F^2`` (so ``r >= ||R||_2``)."""
    f2 = flint.fmpq(0)
    for i in range(R.nrows()):
        for j in range(R.ncols()):
            f2 += R[i, j] * R[i, j]
    f2f = Fraction(int(f2.p), int(f2.q))
    if f2f == 0:
        return f2, Fraction(0)
    approx = float(f2f) ** 0.5
    r = Fraction(f"{approx * (1 + 1e-9):.6e}")
    while r * r < f2f:
        r *= Fraction(11, 10)
    return f2, r


def _shift(X: flint.fmpq_mat, s: flint.fmpq) -> flint.fmpq_mat:
    Y = flint.fmpq_mat(X)
    for i in range(X.nrows()):
        Y[i, i] = Y[i, i] + s
    return Y


def riccati_certificate(A: Any, M: Any, Q: Any, P: Any, *, margin: Any = 0) -> dict[str, Any]:
    """Exact checks for a (rounded) Riccati solution or inequality certificate ``P``.

    Parameters
    ----------
    A, M, Q : array-like
        Problem data; floats are rationalised (shortest round-trip decimals),
        strings taken as exact rationals.  ``M`` and ``Q`` symmetrised.
    P : array-like
        Candidate; rationalised and symmetrised.
    margin : number
        Margin ``mu >= 0`` for the strict-inequality check
        ``A^T P + P A + P M P + Q + mu I < 0``.

    Returns
    -------
    dict
        Plain data: the rational ``A, M, Q, P`` (strings), ``P_positive_definite``
        with its pivots, ``residual_frobenius2`` (exact), ``residual_bound`` r,
        ``shifted_inequality`` (``A^T P + P A + P M P + (Q - r I) <= 0``, true by
        construction, and whether ``Q - r I > 0`` exactly),
        ``strict_inequality`` (``-(R + mu I) > 0`` exactly), ``closed_loop``
        (Routh-Hurwitz of ``A + M P``).
    """
    Aq = rationalize(A) if not _stringy(A) else fmpq_matrix(A)
    Mq = rationalize(M, symmetric=True) if not _stringy(M) else fmpq_matrix(M)
    Qq = rationalize(Q, symmetric=True) if not _stringy(Q) else fmpq_matrix(Q)
    Pq = rationalize(P, symmetric=True) if not _stringy(P) else fmpq_matrix(P)
    mu = _fq(to_fraction(margin))
    return _riccati_checks(Aq, Mq, Qq, Pq, mu)


def _stringy(X: Any) -> bool:
    if isinstance(X, flint.fmpq_mat):
        return True
    if isinstance(X, (list, tuple)) and X and isinstance(X[0], (list, tuple)) and X[0] and isinstance(X[0][0], str):
        return True
    return False


def _riccati_checks(Aq: flint.fmpq_mat, Mq: flint.fmpq_mat, Qq: flint.fmpq_mat, Pq: flint.fmpq_mat,
                    mu: flint.fmpq) -> dict[str, Any]:
    n = Aq.nrows()
    for name, X in (("A", Aq), ("M", Mq), ("Q", Qq), ("P", Pq)):
        if X.nrows() != n or X.ncols() != n:
            raise CertificateError(f"matrix {name} is {X.nrows()}x{X.ncols()}, expected {n}x{n}")
    for name, X in (("M", Mq), ("Q", Qq), ("P", Pq)):
        if not _is_symmetric(X):
            raise CertificateError(f"matrix {name} is not exactly symmetric")
    pd = exact_positive_definite(Pq)
    R = Aq.transpose() * Pq + Pq * Aq + Pq * Mq * Pq + Qq
    f2, r = frobenius_bound(R)
    rq = _fq(r)
    q_shift_pd = exact_positive_definite(_shift(Qq, -rq))
    strict = exact_positive_definite(_shift(-R, -mu))
    cl = exact_hurwitz(Aq + Mq * Pq)
    return {
        "A": matrix_strings(Aq), "M": matrix_strings(Mq), "Q": matrix_strings(Qq), "P": matrix_strings(Pq),
        "P_positive_definite": pd["positive_definite"], "P_pivots": pd["pivots"],
        "residual_frobenius2": str(f2), "residual_bound": str(rq),
        "shifted_inequality": {"statement": "A^T P + P A + P M P + (Q - r I) <= 0 with r = residual_bound",
                               "holds": True, "Q_minus_rI_positive_definite": q_shift_pd["positive_definite"]},
        "strict_inequality": {"statement": "A^T P + P A + P M P + Q + margin I < 0", "margin": str(mu),
                              "holds": strict["positive_definite"]},
        "closed_loop": {"matrix": "A + M P", "hurwitz": cl["hurwitz"], "charpoly": cl["charpoly"]},
        "method": "exact rational arithmetic (python-flint fmpq_mat)",
    }


def check_riccati_certificate(cert: dict[str, Any]) -> list[str]:
    """Re-check a :func:`riccati_certificate` dict from its rational data alone.

    Returns
    -------
    list of str
        Problems found (empty when every stored claim is reproduced exactly).
    """
    problems: list[str] = []
    try:
        Aq, Mq, Qq, Pq = (fmpq_matrix(cert[k]) for k in ("A", "M", "Q", "P"))
        mu = _fq(to_fraction(cert["strict_inequality"]["margin"]))
        again = _riccati_checks(Aq, Mq, Qq, Pq, mu)
        r_stored = to_fraction(cert["residual_bound"])
    except (KeyError, TypeError, CertificateError, ValueError, IndexError) as exc:
        return [f"exact certificate is malformed: {exc}"]
    f2 = to_fraction(again["residual_frobenius2"])
    if to_fraction(cert.get("residual_frobenius2", "-1")) != f2:
        problems.append("stored exact residual does not match the recomputed one")
    if r_stored * r_stored < f2:
        problems.append("stored residual bound r does not satisfy r^2 >= ||R||_F^2")
    for key in ("P_positive_definite",):
        if cert.get(key) != again[key]:
            problems.append(f"{key}: stored {cert.get(key)!r}, recomputed {again[key]!r}")
    if cert.get("P_pivots") != again["P_pivots"]:
        problems.append("stored LDL^T pivots of P do not match")
    if cert.get("strict_inequality", {}).get("holds") != again["strict_inequality"]["holds"]:
        problems.append("strict Riccati inequality claim does not match")
    if cert.get("closed_loop", {}).get("hurwitz") != again["closed_loop"]["hurwitz"]:
        problems.append("closed-loop Hurwitz claim does not match")
    # the shifted claim is re-derived with the stored r (which may be larger than ours)
    rq = _fq(r_stored)
    qpd = exact_positive_definite(_shift(Qq, -rq))["positive_definite"]
    if cert.get("shifted_inequality", {}).get("Q_minus_rI_positive_definite") != qpd:
        problems.append("claim on Q - r I > 0 does not match")
    return problems


def _sign_changes(vals: list[int]) -> int:
    s = [v for v in vals if v != 0]
    return sum(1 for a, b in zip(s, s[1:]) if (a > 0) != (b > 0))


def _sturm_count_nonpositive(q: flint.fmpq_poly) -> int:
    """Number of distinct real roots of ``q`` in ``(-inf, 0)`` (``q(0) != 0`` assumed) by a Sturm sequence."""
    seq = [q, q.derivative()]
    while seq[-1].degree() > 0:
        r = seq[-2] % seq[-1]
        if r == 0:
            break
        seq.append(-r)

    def sgn_at_minus_inf(p: flint.fmpq_poly) -> int:
        d = p.degree()
        lead = p[d]
        s = 1 if lead > 0 else -1
        return s if d % 2 == 0 else -s

    def sgn_at_zero(p: flint.fmpq_poly) -> int:
        c = p[0]
        return (c > 0) - (c < 0)

    return _sign_changes([sgn_at_minus_inf(p) for p in seq]) - _sign_changes([sgn_at_zero(p) for p in seq])


def _arb_fmpq(x: flint.arb) -> flint.fmpq:
    """The exact dyadic rational held by an exact ``arb`` (an endpoint of a ball)."""
    man, exp = x.man_exp()
    e = int(exp)
    return flint.fmpq(int(man) * 2**e) if e >= 0 else flint.fmpq(int(man), 2**-e)


def _negative_root_brackets(f: flint.fmpz_poly) -> list[tuple[flint.fmpq, flint.fmpq]] | None:
    """One rational bracket ``[a, b]``, ``b < 0``, per real root of square-free ``f`` below 0; None if unsettled.

    The complex roots of ``f`` are isolated rigorously in ball arithmetic
    (FLINT's ``arb_fmpz_poly_complex_roots``: real roots are returned with an
    exactly zero imaginary part, non-real ones in balls off the real axis).
    Each negative real root is then confirmed exactly: ``f(a)`` and ``f(b)``
    are non-zero rationals of opposite signs.  ``f(0) != 0`` is assumed.
    Precision is raised until every root is settled (None after 4096 bits).
    """
    deg = f.degree()
    for prec in _ROOT_PRECISIONS:
        try:
            with flint.ctx.workprec(prec):
                roots = f.complex_roots()
        except (ValueError, ArithmeticError):  # isolation failed at this precision: try the next one
            continue
        if sum(m for _, m in roots) != deg:
            continue
        brackets: list[tuple[flint.fmpq, flint.fmpq]] = []
        settled = True
        for z, _ in roots:
            im, re = z.imag, z.real
            if not (im.is_exact() and im.is_zero()):
                settled = settled and (im > 0 or im < 0)
                continue
            if re > 0:
                continue
            a, b = _arb_fmpq(re.lower()), _arb_fmpq(re.upper())
            fa, fb = f(a), f(b)
            if not (re < 0 and b < 0 and fa != 0 and fb != 0 and (fa > 0) != (fb > 0)):
                settled = False
                break
            brackets.append((a, b))
        if settled:
            return brackets
    return None


_ROOT_PRECISIONS = (64, 256, 1024, 4096)


def _hamiltonian_q(Aq: flint.fmpq_mat, Mq: flint.fmpq_mat, Qq: flint.fmpq_mat) -> flint.fmpq_poly:
    """``q`` with ``det(sI - H) = q(s^2)`` for ``H = [[A, M], [-Q, -A^T]]`` (exact characteristic polynomial)."""
    n = Aq.nrows()
    H = flint.fmpq_mat(2 * n, 2 * n)
    for i in range(n):
        for j in range(n):
            H[i, j] = Aq[i, j]
            H[i, n + j] = Mq[i, j]
            H[n + i, j] = -Qq[i, j]
            H[n + i, n + j] = -Aq[j, i]
    p = H.charpoly()
    coeffs = [p[k] for k in range(p.degree() + 1)]
    if any(coeffs[k] != 0 for k in range(1, len(coeffs), 2)):
        raise CertificateError("characteristic polynomial of the Hamiltonian is not even (data not symmetric?)")
    return flint.fmpq_poly([coeffs[k] for k in range(0, len(coeffs), 2)])


def hamiltonian_axis_proof(A: Any, M: Any, Q: Any) -> dict[str, Any]:
    """Exact proof (or disproof) that ``H = [[A, M], [-Q, -A^T]]`` has an eigenvalue on the imaginary axis.

    With ``M``, ``Q`` exactly symmetric, ``H`` is Hamiltonian, so its
    characteristic polynomial is even: ``p(s) = q(s^2)``.  An eigenvalue
    ``i w`` lies on the imaginary axis iff ``q`` has a real root ``t = -w^2 <= 0``.
    ``q(0) = 0`` is checked exactly.  The roots of the square-free part
    ``f = q / gcd(q, q')`` (with the factor ``t`` removed when ``q(0) = 0``) are
    isolated rigorously in ball arithmetic, and every negative one is confirmed
    by an exact sign change of ``f`` on a rational bracket (stored, so anyone
    can re-check the ``on_axis = True`` claim with a few rational evaluations).
    If the isolation does not settle at 4096 bits, a Sturm sequence over the
    rationals counts the roots instead (slow: seconds from n = 20 on).
    When the count is positive, no stabilising solution of
    ``A^T P + P A + P M P + Q = 0`` exists (the closed-loop spectrum of a
    stabilising solution is the stable half of the spectrum of ``H``, which
    then has fewer than ``n`` stable eigenvalues).

    What it proves, and what not: the statement is about the rational data
    (floats are taken at their shortest round-trip decimals), so a float
    ``A, M, Q`` that only approximates a real problem is proved, not the real
    problem.  ``on_axis = True`` proves that no stabilising solution exists.
    ``on_axis = False`` does not prove that one exists: the stable subspace of
    ``H`` may still fail to be a graph (``X1`` singular); for semidefinite
    ``M`` with ``(A, M)`` stabilisable it does (Zhou, Doyle & Glover, Thm 13.7).

    Cost (measured with ``benchmarks/bench_certify.py --riccati-scale``): the
    characteristic polynomial dominates, about 0.2-0.3 s at n = 40 and 5-7 s at
    n = 100 on one core; the root isolation takes milliseconds.

    Returns
    -------
    dict
        ``on_axis`` (bool), ``roots_nonpositive`` (number of distinct roots of
        ``q`` in ``(-inf, 0]``), ``zero_root`` (``q(0) = 0``),
        ``negative_root_brackets`` (``[a, b]`` rational strings, one per root of
        ``q`` in ``(-inf, 0)``, on which ``f`` changes sign; None when the Sturm
        count was used), ``q`` (coefficients, lowest degree first, as strings),
        ``A, M, Q`` (rational strings), ``method``.
    """
    Aq = A if _stringy(A) else rationalize(A)
    Mq = M if _stringy(M) else rationalize(M, symmetric=True)
    Qq = Q if _stringy(Q) else rationalize(Q, symmetric=True)
    Aq, Mq, Qq = fmpq_matrix(Aq), fmpq_matrix(Mq), fmpq_matrix(Qq)
    if not (_is_symmetric(Mq) and _is_symmetric(Qq)):
        raise CertificateError("M and Q must be exactly symmetric")
    q = _hamiltonian_q(Aq, Mq, Qq)
    # square-free part over the integers (same roots, each simple)
    qz = q.numer()
    g = qz.gcd(qz.derivative()) if qz.degree() > 0 else flint.fmpz_poly([1])
    f = qz // g if g.degree() > 0 else qz
    zero_root = f[0] == 0
    if zero_root:
        f = f // flint.fmpz_poly([0, 1])
    brackets = _negative_root_brackets(f) if f.degree() > 0 else []
    if brackets is None:
        fq = flint.fmpq_poly(f)
        count = int(zero_root) + (_sturm_count_nonpositive(fq) if fq.degree() > 0 else 0)
        shown, how = None, "Sturm count over the rationals"
    else:
        count = int(zero_root) + len(brackets)
        shown = [[str(a), str(b)] for a, b in brackets]
        how = ("roots of the square-free part f of q isolated in ball arithmetic, each negative one confirmed by an "
               "exact sign change of f on the stored bracket")
    return {"on_axis": count > 0, "roots_nonpositive": int(count), "zero_root": bool(zero_root),
            "negative_root_brackets": shown,
            "q": [str(q[k]) for k in range(q.degree() + 1)], "A": matrix_strings(Aq), "M": matrix_strings(Mq),
            "Q": matrix_strings(Qq),
            "method": f"exact characteristic polynomial of H = q(s^2); roots of q in (-inf, 0] counted: {how}"}
