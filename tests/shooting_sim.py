"""Independent reference simulator of the piezo stage of paper 000, in plain numpy/scipy.

Written from the paper's equations, sharing no code with idkit's dynamics
(no ``idkit`` import): Li et al., IEEE Access 2020,

* (1)  ``M x'' + D x' + F x = w``;
* (2)  ``w = mu1 u + mu2 theta``;
* (3)  ``theta' = u' - beta |u'| |theta|^(n-1) theta - chi u' |theta|^n``.

The input is a random-phase multisine given as a closed-form function of time
with its exact derivative (no sampling, no hold), integrated by
``scipy.integrate.solve_ivp`` (DOP853, tight tolerances).  A log sampled from
it over exactly one period is what a band-limited reconstruction recovers
exactly, so a fit of idkit's model to it differs from the truth only by
noise and idkit's own RK4 discretisation.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp

__all__ = ["Multisine", "multisine", "piezo_rhs", "simulate_piezo", "piezo_log", "TRUE_OFF", "X0_OFF"]

#: Parameters away from Section IV's values (the model defaults): 15-40 % off, beta > |chi|.
TRUE_OFF = {"M": 1.0, "D": 0.12, "F": 1.3, "mu1": 0.85, "mu2": 1.2, "beta": 1.4, "chi": 0.3, "n": 2.0}
#: An initial state away from rest; theta(0) inside Lemma 1's bound (1/(beta+chi))^(1/n) = 0.767.
X0_OFF = (0.3, -0.2, 0.25)


@dataclass(frozen=True)
class Multisine:
    """``u(t) = a sum_k cos(2 pi k t / T + phi_k)`` over harmonics ``k = 1..K`` of the period ``T``."""

    period: float
    phases: np.ndarray
    amplitude: float

    def value(self, t: float | np.ndarray) -> np.ndarray:
        """u(t)."""
        k = np.arange(1, self.phases.size + 1)
        ph = 2 * np.pi * np.multiply.outer(np.asarray(t, float), k) / self.period + self.phases
        return self.amplitude * np.sum(np.cos(ph), axis=-1)

    def rate(self, t: float | np.ndarray) -> np.ndarray:
        """du/dt, exact."""
        k = np.arange(1, self.phases.size + 1)
        ph = 2 * np.pi * np.multiply.outer(np.asarray(t, float), k) / self.period + self.phases
        return -self.amplitude * np.sum(np.sin(ph) * (2 * np.pi * k / self.period), axis=-1)


def multisine(period: float, f_max: float, peak: float, seed: int) -> Multisine:
    """Random-phase flat multisine up to ``f_max`` Hz, scaled to ``peak`` on a fine grid."""
    rng = np.random.default_rng(seed)
    K = int(f_max * period)
    ms = Multisine(period, rng.uniform(0, 2 * np.pi, K), 1.0)
    grid = np.linspace(0, period, 20000, endpoint=False)
    return Multisine(period, ms.phases, peak / float(np.max(np.abs(ms.value(grid)))))


def piezo_rhs(t: float, s: np.ndarray, p: dict[str, float], u: Callable, du: Callable) -> list[float]:
    """Right-hand side of (1)-(3) in the states ``(x, x', theta)``."""
    x1, x2, th = s
    uu, ud = float(u(t)), float(du(t))
    w = p["mu1"] * uu + p["mu2"] * th                                                           # (2)
    dth = ud - p["beta"] * abs(ud) * abs(th) ** (p["n"] - 1) * th - p["chi"] * ud * abs(th) ** p["n"]  # (3)
    return [x2, (w - p["D"] * x2 - p["F"] * x1) / p["M"], dth]                                  # (1)


def simulate_piezo(t: np.ndarray, p: dict[str, float], x0: tuple[float, float, float], inp: Multisine, *,
                   rtol: float = 1e-10, atol: float = 1e-12) -> np.ndarray:
    """States ``(N, 3)`` at the times ``t`` (solve_ivp, DOP853)."""
    sol = solve_ivp(piezo_rhs, (float(t[0]), float(t[-1])), list(x0), method="DOP853", t_eval=t, rtol=rtol,
                    atol=atol, args=(p, inp.value, inp.rate))
    if not sol.success:
        raise RuntimeError(sol.message)
    return sol.y.T


def piezo_log(*, n: int = 2000, dt: float = 4e-3, f_max: float = 5.0, peak: float = 2.5, input_seed: int = 1,
              noise_seed: int = 0, sigma: float = 5e-3, params: dict[str, float] | None = None,
              x0: tuple[float, float, float] = X0_OFF) -> dict[str, np.ndarray]:
    """A position log over exactly one input period: ``{"t", "u", "x", "states"}`` (x with white noise)."""
    p = dict(TRUE_OFF if params is None else params)
    t = np.arange(n) * dt
    inp = multisine(n * dt, f_max, peak, input_seed)
    X = simulate_piezo(t, p, x0, inp)
    rng = np.random.default_rng(noise_seed)
    return {"t": t, "u": inp.value(t), "x": X[:, 0] + sigma * rng.standard_normal(n), "states": X}
