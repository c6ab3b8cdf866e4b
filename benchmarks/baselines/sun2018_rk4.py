"""Plain-Python transcription of idkit's closed-loop scheme for the sun2018 example (002, Section 4).

What a careful user would write without CasADi: floats, :mod:`math` and Python lists, the same
equations as ``sun2018_rk4.c`` (plant (34), the Section 4 tan-type BLF controller and adaptive law
(32), ``y_r = A cos(omega t)``) and the same scheme as idkit's simulator (fixed-step RK4, delayed
states read from the grid history by cubic Hermite interpolation with the stage-1 derivatives as
rates, history constant at the initial state with rate 0 before ``t = 0``).  Records
``(x1, x2, theta_hat, u, e)`` per grid point and the metrics idkit reports.
"""
from __future__ import annotations

import math

__all__ = ["run"]

CENTRES = (-1.5, -0.75, 0.0, 0.75, 1.5)


def _safe_sinc(x: float) -> float:
    if abs(x) < 1e-4:
        return 1.0 - x * x / 6.0 + x**4 / 120.0
    return math.sin(x) / x


def _basis_sq(x: float, w: float) -> float:
    mu = [math.exp(-((x - c) ** 2) / (w * w)) for c in CENTRES]
    s = sum(mu)
    return sum((m / s) ** 2 for m in mu)


def _blf(z: float, kb: float, k: float) -> tuple[float, float]:
    a = math.pi * z * z / (2 * kb * kb)
    return k * (math.pi * z / (2 * kb * kb)) * _safe_sinc(2 * a), z / math.cos(a) ** 2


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
    th1, th2, dA = par["theta1"], par["theta2"], par["d_amp"]
    g1, g2, kb1, kb2 = par["k1"], par["k2"], par["kb1"], par["kb2"]
    a1, a2, gam = par["a1"], par["a2"], par["gamma"]
    amp, om, w = par["amplitude"], par["omega"], par["width"]
    tau1, tau2, transient = par["tau1"], par["tau2"], par["transient"]

    def field(t: float, x1: float, x2: float, th: float, d1: float, d2: float
              ) -> tuple[float, float, float, float, float]:
        yr = amp * math.cos(om * t)
        P1 = _basis_sq(x1, w)
        P2 = P1 * _basis_sq(x2, w)
        z1 = x1 - yr
        s1, v1 = _blf(z1, kb1, g1)
        alpha1 = -(s1 + th * P1 / (2 * a1 * a1) * v1 + 1.5 * v1)
        s2, v2 = _blf(x2 - alpha1, kb2, g2)
        u = -(s2 + th * P2 / (2 * a2 * a2) * v2 + 1.5 * v2)
        dist = dA * math.cos(t)
        return (x2 + th1 * x1 * x1 + math.sin(d1) + dist,
                u + th2 * x1 * x2 - 0.2 * x1 + d2 * math.cos(d2) + dist,
                P1 / (2 * a1 * a1) * v1 * v1 + P2 / (2 * a2 * a2) * v2 * v2 - gam * th, u, z1)

    pre1 = math.ceil(tau1 / h - 1e-9) + 2
    pre2 = math.ceil(tau2 / h - 1e-9) + 2
    hist = [([z0[0]] * (pre1 + 1), [0.0] * (pre1 + 1), pre1), ([z0[1]] * (pre2 + 1), [0.0] * (pre2 + 1), pre2)]

    def read(j: int, s: float) -> float:
        vals, rates, pre = hist[j]
        q = s / h
        i = math.floor(q + 1e-9)
        th = q - i
        if abs(th) < 1e-9:
            th = 0.0
        if th == 0.0:
            i, th = i - 1, 1.0
        y0, m0, y1 = vals[pre + i], rates[pre + i], vals[pre + i + 1]
        m1 = rates[pre + i + 1] if i + 1 > 0 else 0.0
        th2 = th * th
        th3 = th2 * th
        return (2 * th3 - 3 * th2 + 1) * y0 + (th3 - 2 * th2 + th) * h * m0 + (-2 * th3 + 3 * th2) * y1 \
            + (th3 - th2) * h * m1

    x1, x2, th = z0
    rows = []
    sse = emax = energy = 0.0
    zmax = [0.0, 0.0, 0.0]
    for k in range(n_steps):
        t = k * h
        f1 = field(t, x1, x2, th, read(0, t - tau1), read(1, t - tau2))
        u, e = f1[3], f1[4]
        if k == 0:
            hist[0][1][pre1] = f1[0]
            hist[1][1][pre2] = f1[1]
        else:
            hist[0][0].append(x1)
            hist[0][1].append(f1[0])
            hist[1][0].append(x2)
            hist[1][1].append(f1[1])
        t2 = t + h / 2
        b1, b2 = read(0, t2 - tau1), read(1, t2 - tau2)
        f2 = field(t2, x1 + h / 2 * f1[0], x2 + h / 2 * f1[1], th + h / 2 * f1[2], b1, b2)
        f3 = field(t2, x1 + h / 2 * f2[0], x2 + h / 2 * f2[1], th + h / 2 * f2[2], b1, b2)
        f4 = field(t + h, x1 + h * f3[0], x2 + h * f3[1], th + h * f3[2], read(0, t + h - tau1),
                   read(1, t + h - tau2))
        rows.append((x1, x2, th, u, e))
        sse += e * e
        if t >= transient - 1e-12 and abs(e) > emax:
            emax = abs(e)
        energy += h * u * u
        zmax = [max(zmax[0], abs(x1)), max(zmax[1], abs(x2)), max(zmax[2], abs(th))]
        x1 += h / 6 * (f1[0] + 2 * f2[0] + 2 * f3[0] + f4[0])
        x2 += h / 6 * (f1[1] + 2 * f2[1] + 2 * f3[1] + f4[1])
        th += h / 6 * (f1[2] + 2 * f2[2] + 2 * f3[2] + f4[2])
    return rows, {"sse": sse, "emax": emax, "energy": energy, "zmax": zmax}
