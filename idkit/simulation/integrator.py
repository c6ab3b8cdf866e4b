"""Fixed-step RK4 for closed loops with delays, as CasADi functions.

One step maps ``(carry, window, P)`` to the next carry and a recorded vector:

``carry = [k, z, short histories (values, rates), metrics, transient]``

* ``k`` is the step counter (time ``t = k h`` is exact in floating point);
* every delayed argument ``j`` reads the delayed expression ``e_j`` and its
  rate on the time grid by cubic Hermite interpolation (fourth-order
  accurate, like RK4).  Before ``t = 0`` the history is constant at
  ``e_j(0, z0)`` with zero rate; the interval ending at ``t = 0`` uses the
  left-limit rate 0, so the kink of the history at ``t = 0`` is exact;
* *short* delays (at most 8 steps, e.g. the one-sample time-delay estimate)
  keep their few grid points in the carry, shifted each step; *long* delays
  read a window of the history, a mapped (not carried) input of the block,
  filled by the driver from the recorded grid values.  Blocks are no longer
  than the shortest long delay, so every window is known before its block
  starts, and the carry stays small;
* ``metrics`` accumulate, on the grid points, the sum of squared tracking
  errors, their maximum after the transient, the control energy, the
  maximum absolute value of every state and of every constrained signal,
  and the count of non-finite steps;
* ``transient`` (the start of the window of ``tracking_max_after_transient``) is carried
  unchanged, a value rather than a constant of the step, so runs that differ only in it share
  one compiled step.

Stage times ``t + c h`` read delayed values at ``t + c h - tau``: the first
stage (``c = 0``) reads the history before the current point is pushed,
the later stages after, so a delay of one step (the time-delay estimate of
000 eq. 16) is exact at grid points.  Delays must be at least one step.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from idkit.simulation.closedloop import ClosedLoopSystem
from idkit.errors import ModelError

__all__ = ["StepLayout", "build_step", "delay_geometry", "SHORT_DELAY_STEPS", "LONG_WINDOW"]


@dataclass(frozen=True)
class StepLayout:
    """Where things sit in the carry and in the recorded vector.

    Attributes
    ----------
    nz : int
        Closed-loop state size.
    geometry : tuple of (bool, int, int)
        Per delay: short?, window offset A, width W (see :func:`delay_geometry`).
    short, long : tuple of int
        Indices of the short (carried) and long (windowed) delays.
    n_carry : int
        Carry length.
    metric_slices : dict
        Name -> (start, stop) of each metric group in the carry.
    rec_names : list of str
        Names of the recorded values (states, inputs, signals) in order.
    """

    nz: int
    geometry: tuple[tuple[bool, int, int], ...]
    short: tuple[int, ...]
    long: tuple[int, ...]
    n_carry: int
    metric_slices: dict[str, tuple[int, int]]
    rec_names: list[str]
    error_names: tuple[str, ...]
    limit_names: tuple[str, ...]


def _hermite(y0: ca.SX, m0: ca.SX, y1: ca.SX, m1: ca.SX, th: ca.SX | float, h: float) -> tuple[ca.SX, ca.SX]:
    th2 = th * th
    th3 = th2 * th
    h00, h10, h01, h11 = 2 * th3 - 3 * th2 + 1, th3 - 2 * th2 + th, -2 * th3 + 3 * th2, th3 - th2
    d00, d10, d01, d11 = 6 * th2 - 6 * th, 3 * th2 - 4 * th + 1, -6 * th2 + 6 * th, 3 * th2 - 2 * th
    val = h00 * y0 + h10 * h * m0 + h01 * y1 + h11 * h * m1
    rate = (d00 * y0 + d10 * h * m0 + d01 * y1 + d11 * h * m1) / h
    return val, rate


def _read(vals: ca.SX, rates: ca.SX, q: ca.SX | float, k: ca.SX, end_offset: int, h: float,
          qrange: tuple[float, float]) -> tuple[ca.SX, ca.SX]:
    """Interpolate a history at buffer position ``q`` (0 = oldest point).

    ``end_offset``: global index of the last buffer point is ``k + end_offset``.
    """
    nb = int(vals.numel())

    def piece(i: int, th: ca.SX | float) -> tuple[ca.SX, ca.SX]:
        if i < 0 or i + 1 > nb - 1:
            raise ModelError("delay history too short (internal sizing error)")
        g_right = k + end_offset - (nb - 1) + i + 1  # global index of the right end
        m1 = ca.if_else(g_right > 0.5, rates[i + 1], 0.0)
        return _hermite(vals[i], rates[i], vals[i + 1], m1, th, h)

    if not isinstance(q, ca.SX):
        qi = float(q)
        i = math.floor(qi + 1e-9)
        th = qi - i
        if abs(th) < 1e-9:
            th = 0.0
        if th == 0.0 and i >= 1:
            i, th = i - 1, 1.0
        return piece(i, th)
    lo = max(0, math.floor(qrange[0] - 1e-9))
    hi = min(nb - 2, math.floor(qrange[1] + 1e-9))
    val = ca.SX(0)
    rate = ca.SX(0)
    for i in range(lo, hi + 1):
        conds = []
        if i > lo:
            conds.append(q >= i)
        if i < hi:
            conds.append(q < i + 1)
        inside = conds[0] if len(conds) == 1 else (ca.logic_and(*conds) if conds else ca.SX(1))
        v, r = piece(i, q - i)
        val = val + ca.if_else(inside, v, 0.0)
        rate = rate + ca.if_else(inside, r, 0.0)
    return val, rate


SHORT_DELAY_STEPS = 8


LONG_WINDOW = 18  # per long delay and step: 3 stage times x (y0, m0, y1, m1, theta, 1 - tau')


def delay_geometry(tau_min: float, tau_max: float, h: float) -> tuple[bool, int, int]:
    """``(short, pre, W)`` for a delay.

    Parameters
    ----------
    tau_min, tau_max : float
        Smallest and largest value the delay takes [s] (equal for a constant delay).
    h : float
        Step size [s].

    Returns
    -------
    short : bool
        True when ``ceil(tau_max / h) <= SHORT_DELAY_STEPS``: the few grid points are
        carried and shifted each step.
    pre : int
        Long delays: number of pre-history grid points the driver keeps before ``t = 0``
        (``ceil(tau_max / h) + 2``); 0 for short ones.
    W : int
        Long delays: window rows per step (:data:`LONG_WINDOW`): for each stage time the
        driver resolves the interval and passes its end values, end rates, the position
        ``theta`` in it and the factor ``1 - tau'``; short delays: number of carried points.
    """
    a = int(math.ceil(tau_max / h - 1e-9))
    if a <= SHORT_DELAY_STEPS:
        return True, 0, a + 2
    return False, a + 2, LONG_WINDOW


def build_step(cl: ClosedLoopSystem, h: float, transient: float, record: bool = True
               ) -> tuple[ca.Function, StepLayout]:
    """Build one RK4 step ``(carry, window, P) -> (carry_next, recorded)``.

    Parameters
    ----------
    cl : ClosedLoopSystem
        The assembled closed loop.
    h : float
        Step size.
    transient : float
        Start time of the ``tracking_max_after_transient`` window: not a constant of the step
        (it is the last carry entry, set by the caller's initial carry); kept for the signature.
    record : bool
        Whether the recorded vector holds states, applied inputs and signals
        at the current grid point; it always ends with the long delays'
        expression values and rates (the driver extends their history).
    """
    t, z, P = cl.t, cl.z, cl.P
    nz = int(z.numel())
    nd = len(cl.delays)
    for d in cl.delays:
        if d.tau_min < h * (1 - 1e-9):
            raise ModelError(f"delay {d.name}: tau_min = {d.tau_min:g} s is shorter than the step {h:g} s")
    geo = [delay_geometry(d.tau_min, d.tau_max, h) for d in cl.delays]
    short = [j for j in range(nd) if geo[j][0]]
    long_ = [j for j in range(nd) if not geo[j][0]]

    k = ca.SX.sym("k")
    zk = ca.SX.sym("z", nz)
    sbuf = {j: (ca.SX.sym(f"hv{j}", geo[j][2]), ca.SX.sym(f"hr{j}", geo[j][2])) for j in short}
    wbuf = {j: ca.SX.sym(f"w{j}", LONG_WINDOW) for j in long_}
    err_names = cl.errors
    lim_names = tuple(cl.limits)
    ne, nl = len(err_names), len(lim_names)
    nu = int(cl.u_applied.numel())
    ni = len(cl.invariants)
    n_met = 2 * ne + nu + nz + nl + ni + 2
    met = ca.SX.sym("met", n_met)
    tr = ca.SX.sym("transient")

    zdot_f = ca.Function("zdot", [t, z, P, cl.dval, cl.drate], [cl.zdot])
    dexpr = ca.vertcat(*[d.expr for d in cl.delays]) if nd else ca.SX(0, 1)
    zd_sym = ca.SX.sym("zd", nz)
    drate_expr = (ca.jacobian(dexpr, t) + ca.mtimes(ca.jacobian(dexpr, z), zd_sym)) if nd else ca.SX(0, 1)
    dexpr_f = ca.Function("dexpr", [t, z, P, zd_sym], [dexpr, drate_expr])
    sig_names = list(cl.signals)
    sig_vec = ca.vertcat(*[cl.signals[n] for n in sig_names]) if sig_names else ca.SX(0, 1)
    sig_f = ca.Function("sig", [t, z, P, cl.dval, cl.drate], [sig_vec, cl.u_applied, cl.outputs])

    def delayed_at(c: float, sb: dict[int, tuple[ca.SX, ca.SX]], pushed: bool) -> tuple[ca.SX, ca.SX]:
        vals, rates = [], []
        ts = k * h + c * h
        for j, d in enumerate(cl.delays):
            is_short, A, W = geo[j]
            if not is_short:
                # the driver resolved the interval: (y0, m0, y1, m1, theta, 1 - tau') per stage time
                w = wbuf[j][6 * {0.0: 0, 0.5: 1, 1.0: 2}[c]:][:6]
                v, r = _hermite(w[0], w[1], w[2], w[3], w[4], h)
                vals.append(v)
                rates.append(r * w[5])
                continue
            hv, hr = sb[j]
            end_offset = 0 if pushed else -1
            base = float(-end_offset) + c + (W - 1)
            if d.constant:
                q: ca.SX | float = base - float(d.tau) / h
                qr = (float(q), float(q))
                fac: ca.SX | float = 1.0
            else:
                tau_t = ca.substitute(d.tau, t, ts)
                q = base - tau_t / h
                qr = (base - d.tau_max / h, base - d.tau_min / h)
                fac = ca.substitute(1 - ca.jacobian(d.tau, t), t, ts)
            v, r = _read(hv, hr, q, k, end_offset, h, qr)
            vals.append(v)
            rates.append(r * fac)
        if not nd:
            return ca.SX(0, 1), ca.SX(0, 1)
        return ca.vertcat(*vals), ca.vertcat(*rates)

    tk = k * h
    dv1, dr1 = delayed_at(0.0, sbuf, False)
    k1 = zdot_f(tk, zk, P, dv1, dr1)
    ev, er = dexpr_f(tk, zk, P, k1)
    new_sbuf = {j: (ca.vertcat(sbuf[j][0][1:], ev[j]), ca.vertcat(sbuf[j][1][1:], er[j])) for j in short}
    dv2, dr2 = delayed_at(0.5, new_sbuf, True)
    k2 = zdot_f(tk + h / 2, zk + h / 2 * k1, P, dv2, dr2)
    k3 = zdot_f(tk + h / 2, zk + h / 2 * k2, P, dv2, dr2)
    dv4, dr4 = delayed_at(1.0, new_sbuf, True)
    k4 = zdot_f(tk + h, zk + h * k3, P, dv4, dr4)
    znext = zk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    sv, uv, yv = sig_f(tk, zk, P, dv1, dr1)
    sig_index = {n: i for i, n in enumerate(sig_names)}
    o = 0
    new_met = []
    evals = [sv[sig_index[n]] for n in err_names]
    for i in range(ne):
        new_met.append(met[o + i] + evals[i] ** 2)
    o += ne
    after = tk >= tr - 1e-12
    for i in range(ne):
        new_met.append(ca.if_else(after, ca.fmax(met[o + i], ca.fabs(evals[i])), met[o + i]))
    o += ne
    for i in range(nu):
        new_met.append(met[o + i] + h * uv[i] ** 2)
    o += nu
    for i in range(nz):
        new_met.append(ca.fmax(met[o + i], ca.fabs(zk[i])))
    o += nz
    zindex = {n: i for i, n in enumerate(cl.state_names)}
    uindex = {n: i for i, n in enumerate(cl.input_names)}
    for i, n in enumerate(lim_names):
        if n in sig_index:
            val = sv[sig_index[n]]
        elif n in uindex:
            val = uv[uindex[n]]
        else:
            val = zk[zindex[n]]
        new_met.append(ca.fmax(met[o + i], ca.fabs(val)))
    o += nl
    if ni:
        inv_f = ca.Function("inv", [t, z, P], [ca.vertcat(*[e for _, e in cl.invariants])])
        iv = inv_f(tk, zk, P)
        for i in range(ni):
            new_met.append(ca.fmax(met[o + i], iv[i]))  # largest excess over the bound (0: none)
    o += ni
    bad = ca.logic_not(ca.fabs(ca.sum1(znext)) < 1e300)  # NaN and inf compare false
    new_met.append(met[o] + ca.if_else(bad, 1.0, 0.0))
    # 1 + index of the first step whose result is not finite (0: none so far)
    new_met.append(ca.if_else(ca.logic_and(bad, met[o + 1] == 0), k + 2, met[o + 1]))

    carry = ca.vertcat(k, zk, *[ca.vertcat(*sbuf[j]) for j in short], met, tr)
    carry_next = ca.vertcat(k + 1, znext, *[ca.vertcat(*new_sbuf[j]) for j in short], ca.vertcat(*new_met), tr)
    window = ca.vertcat(*[wbuf[j] for j in long_]) if long_ else ca.SX(0, 1)
    rec_names = (cl.state_names + list(cl.input_names) + list(cl.output_names) + sig_names) if record else []
    hist_out = ca.vertcat(*[ca.vertcat(ev[j], er[j]) for j in long_]) if long_ else ca.SX(0, 1)
    rec = ca.vertcat(zk, uv, yv, sv, hist_out) if record else hist_out
    # merge the subexpressions shared by the stages, the signals and the metrics
    both = ca.cse(ca.vertcat(carry_next, rec))
    n_c = int(carry_next.numel())
    step = ca.Function("cl_step", [carry, window, P], [both[:n_c], both[n_c:]])
    slices = {}
    o = int(carry.numel()) - n_met - 1
    for name, n in (("sse", ne), ("emax", ne), ("energy", nu), ("zmax", nz), ("limmax", nl), ("invariant", ni),
                    ("nonfinite", 1), ("first_bad", 1), ("transient", 1)):
        slices[name] = (o, o + n)
        o += n
    layout = StepLayout(nz=nz, geometry=tuple(geo), short=tuple(short), long=tuple(long_),
                        n_carry=int(carry.numel()), metric_slices=slices, rec_names=rec_names,
                        error_names=err_names, limit_names=lim_names)
    return step, layout
