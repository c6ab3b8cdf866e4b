"""Plain-Python transcription of idkit's closed-loop scheme for the sun2018 example (002, Section 4).

What a careful user would write without CasADi: floats, :mod:`math` and Python lists, the same
equations as ``sun2018_rk4.c`` (plant (34), the Section 4 tan-type BLF controller and adaptive law
(32), ``y_r = A cos(omega t)``) and the same scheme as idkit's simulator (fixed-step RK4, delayed
states read from the grid history by cubic Hermite interpolation with the stage-1 derivatives as
rates, history constant at the initial state with rate 0 before ``t = 0``).  Records
``(x1, x2, theta_hat, u, e)`` per grid point and the metrics idkit reports.

Written lean, as a user timing Python would: the five Gaussian memberships unrolled, the
constants and :mod:`math` functions bound to locals, the histories preallocated (no appends), no
per-call lists or generators.  Same floating-point results as the straightforward loop up to
rounding (the expressions keep the C transcription's order of operations).
"""
from __future__ import annotations

import math

__all__ = ["run"]


def run(n_steps: int, h: float, par: dict[str, float], z0: tuple[float, float, float]
        ) -> tuple[list[tuple[float, ...]], dict[str, float]]:
    """Integrate ``n_steps`` RK4 steps of size ``h``.

    Parameters
    ----------
    n_steps : int
        Number of steps.
    h : float
        Step [s].
    par : dict
        ``theta1, theta2, d_amp, k1, k2, kb1, kb2, a1, a2, gamma, amplitude, omega, width, tau1,
        tau2, transient``.
    z0 : tuple
        ``(x1, x2, theta_hat)`` at ``t = 0`` (and the history before).

    Returns
    -------
    rows : list of tuple
        ``(x1, x2, theta_hat, u, e)`` at every grid point.
    metrics : dict
        ``sse, emax, energy, zmax`` (as idkit accumulates them).
    """
    exp, sin, cos, floor, pi = math.exp, math.sin, math.cos, math.floor, math.pi
    th1, th2, dA = par["theta1"], par["theta2"], par["d_amp"]
    g1, g2, kb1, kb2 = par["k1"], par["k2"], par["kb1"], par["kb2"]
    a1, a2, gam = par["a1"], par["a2"], par["gamma"]
    amp, om, w = par["amplitude"], par["omega"], par["width"]
    tau1, tau2, transient = par["tau1"], par["tau2"], par["transient"]
    ww = w * w
    q1, q2 = 2 * kb1 * kb1, 2 * kb2 * kb2          # 2 kb^2
    ra1, ra2 = 2 * a1 * a1, 2 * a2 * a2            # 2 a^2

    def field(t: float, x1: float, x2: float, th: float, d1: float, d2: float
              ) -> tuple[float, float, float, float, float]:
        yr = amp * cos(om * t)
        # P'P of the normalised Gaussian basis, centres -1.5, -0.75, 0, 0.75, 1.5 (unrolled)
        d = x1 + 1.5; m0 = exp(-d * d / ww)
        d = x1 + 0.75; m1 = exp(-d * d / ww)
        m2 = exp(-x1 * x1 / ww)
        d = x1 - 0.75; m3 = exp(-d * d / ww)
        d = x1 - 1.5; m4 = exp(-d * d / ww)
        s = m0 + m1 + m2 + m3 + m4
        b0, b1, b2, b3, b4 = m0 / s, m1 / s, m2 / s, m3 / s, m4 / s
        P1 = b0 * b0 + b1 * b1 + b2 * b2 + b3 * b3 + b4 * b4
        d = x2 + 1.5; m0 = exp(-d * d / ww)
        d = x2 + 0.75; m1 = exp(-d * d / ww)
        m2 = exp(-x2 * x2 / ww)
        d = x2 - 0.75; m3 = exp(-d * d / ww)
        d = x2 - 1.5; m4 = exp(-d * d / ww)
        s = m0 + m1 + m2 + m3 + m4
        b0, b1, b2, b3, b4 = m0 / s, m1 / s, m2 / s, m3 / s, m4 / s
        P2 = P1 * (b0 * b0 + b1 * b1 + b2 * b2 + b3 * b3 + b4 * b4)
        # BLF terms k sin(a) cos(a) / z and z / cos^2(a), a = pi z^2 / (2 kb^2), sinc safe near 0
        z1 = x1 - yr
        a = pi * z1 * z1 / q1
        x = 2 * a
        sc = 1.0 - x * x / 6.0 + x * x * x * x / 120.0 if abs(x) < 1e-4 else sin(x) / x
        s1 = g1 * (pi * z1 / q1) * sc
        c = cos(a)
        v1 = z1 / (c * c)
        alpha1 = -(s1 + th * P1 / ra1 * v1 + 1.5 * v1)
        z2 = x2 - alpha1
        a = pi * z2 * z2 / q2
        x = 2 * a
        sc = 1.0 - x * x / 6.0 + x * x * x * x / 120.0 if abs(x) < 1e-4 else sin(x) / x
        s2 = g2 * (pi * z2 / q2) * sc
        c = cos(a)
        v2 = z2 / (c * c)
        u = -(s2 + th * P2 / ra2 * v2 + 1.5 * v2)
        dist = dA * cos(t)
        return (x2 + th1 * x1 * x1 + sin(d1) + dist,
                u + th2 * x1 * x2 - 0.2 * x1 + d2 * cos(d2) + dist,
                P1 / ra1 * v1 * v1 + P2 / ra2 * v2 * v2 - gam * th, u, z1)

    pre1 = math.ceil(tau1 / h - 1e-9) + 2
    pre2 = math.ceil(tau2 / h - 1e-9) + 2
    v1s = [z0[0]] * (pre1 + n_steps + 1)
    r1s = [0.0] * (pre1 + n_steps + 1)
    v2s = [z0[1]] * (pre2 + n_steps + 1)
    r2s = [0.0] * (pre2 + n_steps + 1)

    def read(vals: list[float], rates: list[float], pre: int, s: float) -> float:
        q = s / h
        i = floor(q + 1e-9)
        th = q - i
        if -1e-9 < th < 1e-9:
            i -= 1
            th = 1.0
        j = pre + i
        m1 = rates[j + 1] if i + 1 > 0 else 0.0
        th2 = th * th
        th3 = th2 * th
        return (2 * th3 - 3 * th2 + 1) * vals[j] + (th3 - 2 * th2 + th) * h * rates[j] \
            + (-2 * th3 + 3 * th2) * vals[j + 1] + (th3 - th2) * h * m1

    x1, x2, th = z0
    rows = [None] * n_steps
    sse = emax = energy = 0.0
    zm1 = zm2 = zm3 = 0.0
    hh, h6 = h / 2, h / 6
    t_on = transient - 1e-12
    for k in range(n_steps):
        t = k * h
        f10, f11, f12, u, e = field(t, x1, x2, th, read(v1s, r1s, pre1, t - tau1), read(v2s, r2s, pre2, t - tau2))
        v1s[pre1 + k] = x1
        r1s[pre1 + k] = f10
        v2s[pre2 + k] = x2
        r2s[pre2 + k] = f11
        t2 = t + hh
        b1, b2 = read(v1s, r1s, pre1, t2 - tau1), read(v2s, r2s, pre2, t2 - tau2)
        f20, f21, f22, _, _ = field(t2, x1 + hh * f10, x2 + hh * f11, th + hh * f12, b1, b2)
        f30, f31, f32, _, _ = field(t2, x1 + hh * f20, x2 + hh * f21, th + hh * f22, b1, b2)
        t4 = t + h
        f40, f41, f42, _, _ = field(t4, x1 + h * f30, x2 + h * f31, th + h * f32,
                                    read(v1s, r1s, pre1, t4 - tau1), read(v2s, r2s, pre2, t4 - tau2))
        rows[k] = (x1, x2, th, u, e)
        sse += e * e
        ae = abs(e)
        if ae > emax and t >= t_on:
            emax = ae
        energy += h * u * u
        if abs(x1) > zm1:
            zm1 = abs(x1)
        if abs(x2) > zm2:
            zm2 = abs(x2)
        if abs(th) > zm3:
            zm3 = abs(th)
        x1 += h6 * (f10 + 2 * f20 + 2 * f30 + f40)
        x2 += h6 * (f11 + 2 * f21 + 2 * f31 + f41)
        th += h6 * (f12 + 2 * f22 + 2 * f32 + f42)
    return rows, {"sse": sse, "emax": emax, "energy": energy, "zmax": [zm1, zm2, zm3]}
