"""A small library of standard controllers for any plant: PID, state feedback, LQR.

These are the textbook laws a control engineer reaches for first (the
papers' controllers stay in their own modules):

* :func:`pid`: parallel PID on one tracked signal, derivative on the
  measurement through a first-order filter ``D = (y - y_f) / T_f`` with
  ``y_f' = (y - y_f) / T_f`` (so ``D ~ y'`` below ``1/T_f``), input limits and
  back-calculation anti-windup ``I' = k_i e + (u - v) / T_t`` (Astrom & Hagglund);
* :func:`state_feedback`: ``u = u_op - K_x (x - x_op) - K_z z + N (r - r_op)``
  with optional integral action ``z' = y - r`` (``N = 0`` then) or the static
  reference gain ``N = -(C (A - B K)^-1 B)^+`` without it;
* :func:`lqr`: the gain ``K = R^-1 B^T P`` from the stabilising solution of
  ``A^T P + P A - P B R^-1 B^T P + Q = 0``, solved and checked by
  :func:`idkit.certification.riccati.solve_riccati`.

:func:`trim` finds an operating point ``f(x, u) = 0`` and
:func:`closed_loop_jacobian` linearises the implemented closed loop (plant and
controller together) for the exact Routh-Hurwitz certificate.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import casadi as ca
import numpy as np

from idkit.blocks import saturation
from idkit.controller import Controller, ControllerBuilder
from idkit.errors import DesignError, SolverError
from idkit.model import Model

__all__ = ["tracked_signal", "trim", "lqr", "pid", "state_feedback", "closed_loop_jacobian", "reference_gain",
           "charpoly_coefficients", "hurwitz_determinants", "GainPolynomial", "PolynomialOps"]


def tracked_signal(plant: Model, name: str, params: Sequence[float]) -> ca.SX:
    """The tracked signal as an expression of the plant states: a state, or an output with the parameters inserted.

    Parameters
    ----------
    plant : Model
        The plant.
    name : str
        A state name or an output name (an output must not depend on the inputs).
    params : sequence of float
        Plant parameter vector (the controller's model of the plant).

    Raises
    ------
    DesignError
        Unknown name, or an output with direct feedthrough.
    """
    if name in plant.state_names:
        return plant.state(name)
    if name in plant.output_names:
        y = plant.y[plant.output_names.index(name)]
        if ca.depends_on(y, plant.u):
            raise DesignError(f"output {name!r} depends on the input; track a state or an output without feedthrough",
                              key="controller.signal")
        return ca.substitute(y, plant.p, ca.DM(np.asarray(params, float)))
    raise DesignError(f"{name!r} is neither a state nor an output of {plant.name} (states: "
                      f"{', '.join(plant.state_names)}; outputs: {', '.join(plant.output_names)})",
                      key="controller.signal")


def trim(plant: Model, params: Sequence[float], states: Mapping[str, float], inputs: Mapping[str, float],
         guess: Mapping[str, float] | None = None, *, tol: float = 1e-10, max_iter: int = 100
         ) -> tuple[np.ndarray, np.ndarray, float]:
    """Operating point ``f(x_op, u_op) = 0`` with some states and inputs given.

    Newton's method with backtracking on the unknown states and inputs; there must be
    at most as many unknowns as states.  With fewer (more values given than needed) the
    given values must be consistent: Gauss-Newton then has to reach ``f = 0`` all the same.

    Parameters
    ----------
    plant : Model
        The plant (delays set to their current values, ``ud = 0``, ``t = 0``).
    params : sequence of float
        Parameter vector.
    states, inputs : mapping
        The given part of the operating point.
    guess : mapping, optional
        Start values of the unknowns (default: the model's initial state, 0 for inputs).
    tol : float
        Accepted ``||f||_inf``, relative to the size of the terms ``1 + max_i sum_j |df_i/dz_j| |z_j|``.
    max_iter : int
        Newton iterations.

    Returns
    -------
    (x_op, u_op, residual)
        ``residual`` is ``||f(x_op, u_op)||_inf``.

    Raises
    ------
    DesignError
        Unknown names, or more unknowns than states.
    SolverError
        Newton does not reach the tolerance (no equilibrium found).
    """
    m = plant.without_delays()
    for k in states:
        if k not in m.state_names:
            raise DesignError(f"{k!r} is not a state of {m.name}", key="operating_point.states")
    for k in inputs:
        if k not in m.input_names:
            raise DesignError(f"{k!r} is not an input of {m.name}", key="operating_point.inputs")
    names = m.state_names + m.input_names
    given = {**states, **inputs}
    unknown = [n for n in names if n not in given]
    if len(unknown) > m.nx:
        raise DesignError(f"give {len(names) - m.nx} of the states and inputs so that f(x, u) = 0 fixes the rest "
                          f"(given {len(given)}: {sorted(given) or 'none'})", key="operating_point")
    g = dict(guess or {})
    z0 = {**dict(zip(m.state_names, m.x0)), **{n: 0.0 for n in m.input_names}}
    z = np.array([float(g.get(n, z0[n])) for n in unknown])
    xu = ca.vertcat(m.x, m.u)
    zs = ca.SX.sym("z", len(unknown))
    full = [ca.SX(given[n]) if n in given else zs[unknown.index(n)] for n in names]
    rhs = ca.substitute(m.rhs, xu, ca.vertcat(*full))
    rhs = ca.substitute(rhs, ca.vertcat(m.t, m.ud, m.p), ca.vertcat(0, ca.DM.zeros(m.nu), ca.DM(np.asarray(params, float))))
    F = ca.Function("trim", [zs], [rhs, ca.jacobian(rhs, zs)])
    res = math.inf

    def tolerance(zv: np.ndarray) -> float:
        # relative to the size of the terms: 1 + max_i sum_j |df_i/dz_j| |z_j|
        Jv = np.array(F(zv)[1], float)
        return tol * (1.0 + float(np.max(np.abs(Jv) @ np.abs(zv)))) if Jv.size else tol

    for _ in range(max_iter):
        fv, J = (np.array(v, float) for v in F(z))
        fv = fv.ravel()
        res = float(np.max(np.abs(fv))) if fv.size else 0.0
        if res <= tolerance(z):
            break
        try:
            step = np.linalg.lstsq(J, -fv, rcond=None)[0]
        except np.linalg.LinAlgError:
            break
        lam = 1.0
        while lam > 1e-8:
            zn = z + lam * step
            fn = np.array(F(zn)[0], float).ravel()
            if np.all(np.isfinite(fn)) and np.max(np.abs(fn)) < res:
                z = zn
                break
            lam /= 2
        else:
            break
    fv = np.array(F(z)[0], float).ravel()
    res = float(np.max(np.abs(fv))) if fv.size else 0.0
    if not (np.all(np.isfinite(z)) and res <= tolerance(z)):
        if len(unknown) < m.nx:
            raise SolverError(f"no operating point with the given values ({', '.join(sorted(given))}): "
                              f"||f(x, u)|| = {res:.3g} at best (more values given than needed, and they are not "
                              f"consistent with an equilibrium)")
        raise SolverError(f"no operating point found: ||f(x, u)|| = {res:.3g} after Newton (unknowns "
                          f"{', '.join(unknown)}); give a better operating_point.guess or other fixed values")
    vals = {**given, **dict(zip(unknown, z))}
    return (np.array([vals[n] for n in m.state_names], float), np.array([vals[n] for n in m.input_names], float), res)


def lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """LQR gain ``K = R^-1 B^T P`` (``u = -K x``) and the stabilising Riccati solution ``P``.

    Parameters
    ----------
    A, B : ndarray
        Linear(ised) dynamics ``x' = A x + B u``.
    Q, R : ndarray
        Weights, ``Q`` symmetric positive semidefinite, ``R`` symmetric positive definite.

    Returns
    -------
    (K, P)

    Raises
    ------
    DesignError
        ``R`` not positive definite, or no stabilising positive-definite solution
        (e.g. ``(A, B)`` not stabilisable or ``(Q, A)`` with unobservable modes on the axis).
    """
    from idkit.certification.problem import RiccatiProblem
    from idkit.certification.riccati import solve_riccati

    A, B = np.atleast_2d(np.asarray(A, float)), np.asarray(B, float).reshape(np.shape(A)[0], -1)
    Q, R = np.atleast_2d(np.asarray(Q, float)), np.atleast_2d(np.asarray(R, float))
    if np.linalg.eigvalsh((R + R.T) / 2)[0] <= 0:
        raise DesignError("R must be positive definite", key="controller.r")
    Rinv = np.linalg.inv(R)
    sol = solve_riccati(RiccatiProblem("lqr", A, -B @ Rinv @ B.T, (Q + Q.T) / 2))
    if not sol.exists or sol.P is None:
        raise DesignError(f"the LQR Riccati equation has no stabilising solution: {sol.reason}", key="controller")
    if not sol.positive_definite:
        raise DesignError("the LQR Riccati solution is not positive definite (a state has zero weight and is "
                          "unobservable from Q)", key="controller.q")
    return Rinv @ B.T @ sol.P, sol.P


def reference_gain(A: np.ndarray, B: np.ndarray, C: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Static reference gain ``N = -(C (A - B K)^-1 B)^+`` so that ``y -> r`` for constant ``r`` (no integral action).

    Parameters
    ----------
    A, B : ndarray
        Linearised plant.
    C : ndarray
        Row of the tracked signal, shape ``(1, n)``.
    K : ndarray
        State-feedback gain, ``u = -K x``.

    Raises
    ------
    DesignError
        ``A - B K`` singular or the DC gain to the tracked signal is zero.
    """
    Acl = A - B @ K
    try:
        dc = -np.atleast_2d(C) @ np.linalg.solve(Acl, B)
    except np.linalg.LinAlgError:
        raise DesignError("A - B K is singular: no static reference gain (use integral = true)",
                          key="controller") from None
    if not np.any(np.abs(dc) > 1e-12):
        raise DesignError("the tracked signal has zero DC gain from the input: no static reference gain",
                          key="controller.signal")
    return np.linalg.pinv(dc)


def _limited(v: ca.SX, lo: float | None, hi: float | None) -> ca.SX:
    if lo is None and hi is None:
        return v
    lo_ = -1e300 if lo is None else lo
    hi_ = 1e300 if hi is None else hi
    if lo is None or hi is None:
        return ca.fmin(ca.fmax(v, lo_), hi_)
    c, half = 0.5 * (lo_ + hi_), 0.5 * (hi_ - lo_)
    return c + saturation(v - c, half)


def pid(plant: Model, *, signal: ca.SX, input: str, kp: float, ki: float, kd: float, tf: float,
        tt: float | None = None, u_min: float | None = None, u_max: float | None = None,
        u_ff: float = 0.0, name: str = "pid") -> Controller:
    """PID with derivative filter, input limits and back-calculation anti-windup.

    ``e = r - y``, ``v = u_ff + k_p e + I - k_d (y - y_f) / T_f``, ``u = sat(v)``,
    ``I' = k_i e + (u - v) / T_t``, ``y_f' = (y - y_f) / T_f``.

    Parameters
    ----------
    plant : Model
        The plant.
    signal : casadi.SX
        Tracked signal ``y`` as an expression of the plant states (:func:`tracked_signal`).
    input : str
        The plant input the PID drives (every other input is held at 0).
    kp, ki, kd : float
        Gains (declared as controller gains, so they can be varied).
    tf : float
        Derivative filter time constant [s] (> 0).
    tt : float, optional
        Anti-windup tracking time constant [s]; None: no back-calculation.
    u_min, u_max : float, optional
        Input limits.
    u_ff : float
        Constant feedforward (the operating-point input).
    name : str
        Controller name.
    """
    if not tf > 0:
        raise DesignError("the derivative filter time constant must be positive", key="controller.tf")
    cb = ControllerBuilder(name, plant, description="PID (parallel form), derivative on the measurement through a "
                                                    "first-order filter, back-calculation anti-windup")
    gp = cb.gain("kp", kp, unit="input/signal")
    gi = cb.gain("ki", ki, unit="input/(signal s)")
    gd = cb.gain("kd", kd, unit="input s/signal")
    r = cb.reference("r", derivatives=0)[0]
    integ = cb.state("integral", initial=0.0, description="integral term I (input units)")
    yf = cb.state("y_filtered", initial=0.0, description="filtered measurement y_f")
    e = r - signal
    deriv = (signal - yf) / tf
    v = u_ff + gp * e + integ - gd * deriv
    u = _limited(v, u_min, u_max)
    aw = (u - v) / tt if tt is not None and tt > 0 else 0.0
    cb.ode("integral", gi * e + aw)
    cb.ode("y_filtered", deriv)
    for n in plant.input_names:
        cb.law(n, u if n == input else ca.SX(0.0))
    cb.signal("e", e)
    cb.signal("v_unsat", v)
    return cb.build()


def state_feedback(plant: Model, K: np.ndarray, x_op: Sequence[float], u_op: Sequence[float], *,
                   signal: ca.SX | None = None, integral: bool = False, N: np.ndarray | None = None,
                   r_op: float = 0.0, limits: Mapping[str, tuple[float | None, float | None]] | None = None,
                   tt: float | None = None, name: str = "state_feedback") -> Controller:
    """State feedback about an operating point, with optional integral action.

    ``u = sat(u_op - K_x (x - x_op) - K_z z + N (r - r_op))``, ``z' = y - r`` when
    ``integral`` (the last column of ``K`` is ``K_z``); with one input and limits,
    back-calculation ``z' = y - r - (u - v) / (K_z T_t)``.

    Parameters
    ----------
    plant : Model
        The plant.
    K : ndarray
        Gain, shape ``(nu, nx)`` or ``(nu, nx + 1)`` with integral action.
    x_op, u_op : sequence of float
        Operating point.
    signal : casadi.SX, optional
        Tracked signal (needed for a reference).
    integral : bool
        Integral action on ``y - r``.
    N : ndarray, optional
        Reference gain ``(nu, 1)`` (without integral action).
    r_op : float
        Value of the tracked signal at the operating point.
    limits : mapping, optional
        ``input -> (lo, hi)``.
    tt : float, optional
        Anti-windup tracking time constant [s] (one input, integral action).
    name : str
        Controller name.
    """
    nx, nu = plant.nx, plant.nu
    K = np.atleast_2d(np.asarray(K, float))
    want = (nu, nx + (1 if integral else 0))
    if K.shape != want:
        raise DesignError(f"the gain must have shape {want} (inputs x (states{' + integral' if integral else ''})), "
                          f"got {K.shape}", key="controller.gain")
    cb = ControllerBuilder(name, plant, description="state feedback about an operating point"
                                                    + (" with integral action" if integral else ""))
    kx = [[cb.gain(f"K_{i}_{j}", float(K[i, j])) for j in range(nx)] for i in range(nu)]
    kz = [cb.gain(f"Kz_{i}", float(K[i, nx])) for i in range(nu)] if integral else None
    if signal is not None:
        r = cb.reference("r", derivatives=0)[0]
    else:
        r = None
    z = cb.state("z_integral", initial=0.0, description="integral z of y - r") if integral else None
    dx = [plant.x[j] - float(x_op[j]) for j in range(nx)]
    vs, us = [], []
    lim = dict(limits or {})
    for i, n in enumerate(plant.input_names):
        v = float(u_op[i]) - sum(kx[i][j] * dx[j] for j in range(nx))
        if integral:
            v = v - kz[i] * z  # type: ignore[index]
        elif N is not None and r is not None:
            v = v + float(np.asarray(N, float).reshape(nu, -1)[i, 0]) * (r - r_op)
        lo, hi = lim.get(n, (None, None))
        u = _limited(v, lo, hi)
        cb.law(n, u)
        vs.append(v)
        us.append(u)
    if integral:
        if signal is None or r is None:
            raise DesignError("integral action needs a tracked signal", key="controller.signal")
        zdot = signal - r
        if nu == 1 and tt is not None and tt > 0 and float(K[0, nx]) != 0.0:
            zdot = zdot - (us[0] - vs[0]) / (kz[0] * tt)  # type: ignore[index]
        cb.ode("z_integral", zdot)
    if signal is not None and r is not None:
        cb.signal("e", r - signal)
    return cb.build()


def closed_loop_jacobian(controller: Controller, params: Sequence[float], gains: Sequence[float],
                         x_op: Sequence[float], xc_op: Sequence[float], r_op: float | Sequence[float] = 0.0,
                         t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Jacobian of the implemented closed loop ``(x, x_c)' = F(x, x_c)`` at an operating point, and ``F`` there.

    The plant's delayed arguments are set to their current values and its
    input rate to 0; the reference symbols are held at ``r_op`` (derivatives 0).

    Parameters
    ----------
    controller : Controller
        The controller (its plant is ``controller.plant``).
    params, gains : sequence of float
        Plant parameter vector and controller gain vector.
    x_op, xc_op : sequence of float
        Plant and controller states at the operating point.
    r_op : float or sequence of float
        Reference values (every reference symbol and derivative, in ``controller.r`` order; a scalar fills
        the values and sets derivatives to 0).
    t : float
        Time at which to evaluate.

    Returns
    -------
    (A_cl, F_op)
        ``A_cl`` of shape ``(nx + nxc, nx + nxc)`` and the closed-loop right-hand side at the point
        (zero at an equilibrium).
    """
    pl = controller.plant.without_delays()
    if controller.d.numel():
        raise DesignError("closed_loop_jacobian: controllers with delayed arguments are not supported")
    rhs = ca.substitute(pl.rhs, pl.u, controller.law)
    rhs = ca.substitute(rhs, pl.ud, ca.DM.zeros(pl.nu))
    xall = ca.vertcat(pl.x, controller.xc)
    F = ca.vertcat(rhs, controller.rhs)
    if np.ndim(r_op) == 0:
        rv = []
        for _, k in controller.reference_names:
            rv += [float(r_op)] + [0.0] * k
    else:
        rv = [float(v) for v in r_op]  # type: ignore[union-attr]
    fun = ca.Function("cl", [pl.t, xall, pl.p, controller.g, controller.r], [ca.jacobian(F, xall), F])
    J, Fv = fun(t, np.concatenate([np.asarray(x_op, float), np.asarray(xc_op, float)]), np.asarray(params, float),
                np.asarray(gains, float), np.asarray(rv, float))
    return np.array(J, float), np.array(Fv, float).ravel()


def _matmul(X: list, Y: list) -> list:
    n, m, p = len(X), len(Y), len(Y[0])
    out = []
    for i in range(n):
        row = []
        for j in range(p):
            acc: Any = 0
            for k in range(m):
                a, b = X[i][k], Y[k][j]
                if isinstance(a, int) and a == 0 or isinstance(b, int) and b == 0:
                    continue
                acc = a * b if isinstance(acc, int) and acc == 0 else acc + a * b
            row.append(acc)
        out.append(row)
    return out


def charpoly_coefficients(A: list, ops: Any) -> list:
    """Coefficients ``[c1, ..., cn]`` of ``det(sI - A) = s^n + c1 s^(n-1) + ... + cn`` (Faddeev-LeVerrier).

    Works in any arithmetic of :class:`idkit.certification.conditions.Ops` (floats, balls, duals): only
    sums, products and division by the integers ``1..n`` (taken as exact constants).

    Parameters
    ----------
    A : list of lists
        Square matrix (exact zeros as the int 0 are skipped).
    ops : Ops
        The arithmetic.
    """
    from fractions import Fraction

    n = len(A)
    M = [[1 if i == j else 0 for j in range(n)] for i in range(n)]
    c = []
    for k in range(1, n + 1):
        AM = _matmul(A, M)
        tr: Any = 0
        for i in range(n):
            tr = tr + AM[i][i]
        ck = tr * ops.const(Fraction(-1, k))
        c.append(ck)
        M = [[AM[i][j] + ck if i == j else AM[i][j] for j in range(n)] for i in range(n)]
    return c


def _det(M: list) -> Any:
    """Determinant by Laplace expansion along the first row (exact zeros skipped)."""
    n = len(M)
    if n == 1:
        return M[0][0]
    acc: Any = 0
    for j in range(n):
        a = M[0][j]
        if isinstance(a, int) and a == 0:
            continue
        term = a * _det([row[:j] + row[j + 1:] for row in M[1:]])
        acc = acc + term if j % 2 == 0 else acc - term
    return acc


def hurwitz_determinants(c: list) -> list:
    """Leading principal minors ``[D1, ..., Dn]`` of the Hurwitz matrix of ``s^n + c1 s^(n-1) + ... + cn``.

    The polynomial is Hurwitz iff every ``Dk > 0`` (Routh-Hurwitz); Laplace expansion, for small ``n``.

    Parameters
    ----------
    c : list
        ``[c1, ..., cn]`` in any arithmetic supporting ``+``, ``-``, ``*``.
    """
    n = len(c)
    a = [1] + list(c)

    def coef(k: int) -> Any:
        return a[k] if 0 <= k <= n else 0

    H = [[coef(2 * (j + 1) - (i + 1)) for j in range(n)] for i in range(n)]
    return [_det([row[:k] for row in H[:k]]) for k in range(1, n + 1)]


class GainPolynomial:
    """A polynomial in named gains with exact rational coefficients (``{exponents: Fraction}``).

    Used to expand the characteristic polynomial and the Hurwitz minors of an affine closed-loop
    matrix ``A_0 + sum_k g_k A_k`` once, so that a condition evaluates a short sum of monomials
    instead of the whole elimination (far less interval overestimation).

    Parameters
    ----------
    terms : dict
        ``{exponent tuple: coefficient}``.
    nvars : int
        Number of gains.
    """

    def __init__(self, terms: dict, nvars: int) -> None:
        self.terms = {e: c for e, c in terms.items() if c != 0}
        self.nvars = nvars

    @classmethod
    def constant(cls, c: Any, nvars: int) -> "GainPolynomial":
        """The constant ``c`` (a Fraction or int)."""
        from fractions import Fraction

        return cls({(0,) * nvars: Fraction(c)}, nvars)

    @classmethod
    def variable(cls, k: int, nvars: int) -> "GainPolynomial":
        """The ``k``-th gain."""
        from fractions import Fraction

        e = [0] * nvars
        e[k] = 1
        return cls({tuple(e): Fraction(1)}, nvars)

    def _lift(self, other: Any) -> "GainPolynomial":
        return other if isinstance(other, GainPolynomial) else GainPolynomial.constant(other, self.nvars)

    def __add__(self, other: Any) -> "GainPolynomial":
        out = dict(self.terms)
        for e, c in self._lift(other).terms.items():
            out[e] = out.get(e, 0) + c
        return GainPolynomial(out, self.nvars)

    __radd__ = __add__

    def __neg__(self) -> "GainPolynomial":
        return GainPolynomial({e: -c for e, c in self.terms.items()}, self.nvars)

    def __sub__(self, other: Any) -> "GainPolynomial":
        return self + (-self._lift(other))

    def __rsub__(self, other: Any) -> "GainPolynomial":
        return self._lift(other) - self

    def __mul__(self, other: Any) -> "GainPolynomial":
        o = self._lift(other)
        out: dict = {}
        for e1, c1 in self.terms.items():
            for e2, c2 in o.terms.items():
                e = tuple(a + b for a, b in zip(e1, e2))
                out[e] = out.get(e, 0) + c1 * c2
        return GainPolynomial(out, self.nvars)

    __rmul__ = __mul__

    def evaluate(self, values: Sequence[Any], ops: Any) -> Any:
        """The polynomial at ``values`` (one per gain) in the arithmetic ``ops``."""
        acc: Any = 0
        for e, c in self.terms.items():
            term: Any = ops.const(c)
            for v, k in zip(values, e):
                for _ in range(k):
                    term = term * v
            acc = acc + term
        return acc


class PolynomialOps:
    """The ``const`` of :class:`idkit.certification.conditions.Ops` for :class:`GainPolynomial` arithmetic.

    Parameters
    ----------
    nvars : int
        Number of gains.
    """

    def __init__(self, nvars: int) -> None:
        self.nvars = nvars

    def const(self, x: Any) -> GainPolynomial:
        """The constant ``x``."""
        return GainPolynomial.constant(x, self.nvars)
