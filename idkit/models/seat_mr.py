"""Vehicle seat suspension with an MR damper, a dead-zone and an input delay (paper 001).

Do & Van (2020), Section 3.1, eqs. (57)-(59), with the damper force of
(60)-(64) and the dead-zone of (5)-(7).

States (eq. 59): ``xs = x11`` seat displacement, ``vs = x22`` seat velocity,
``x1 = x33`` driver (torso) displacement, ``v1 = x44`` driver velocity.
Input: ``u``, the control command; the plant receives it ``tau`` seconds late
(Table 1: ``tau = 0.1 s``) and turns it into the damper force through the
dead-zone (5)-(6)::

    F_MR = sat_Fmax( beta*u + varphi(u) + delta(u') )        (5), (60), (63)

    m_s xs'' = -k_s (xs - x0) - c_s (xs' - x0') + k_1 (x1 - xs) + c_1 (x1' - xs') + F_MR   (57)
    m_1 x1'' = -k_1 (x1 - xs) - c_1 (x1' - xs')                                         (58)/(59)

Choices and corrections (the paper takes its numbers from its ref. [13], which
is not available here):

* Eq. (58) prints ``+ c_1 (x1' - xs')``, an anti-damping term; eq. (59)'s
  ``f22`` has ``- c_1/m_1 (x44 - x22)``.  We follow (59) (physically correct).
* Seat and driver numbers (a driver's seat, chosen to be physically sensible):
  ``m_s = 15 kg`` (seat frame, cushion and moving suspension parts),
  ``k_s = 10 kN/m``, ``c_s = 200 N s/m`` (passive seat mode near 1.8 Hz with
  the driver on it), ``m_1 = 60 kg`` (driver's body on the cushion),
  ``k_1 = 50 kN/m``, ``c_1 = 1200 N s/m`` (body mode near 5 Hz with damping
  ratio about 0.3, typical of seated-human models).
* The damper force is saturated at ``F_max = 1000 N`` (Section 3.2: "maximum
  force of MR damper is 1000 N at 2 A").  The paper treats ``u = F_MR`` as an
  ideal bidirectional force; a real MR damper can only dissipate.  Option
  ``semi_active=True`` zeroes the force whenever it would push energy into
  the seat-floor stroke (``F (xs' - x0') > 0``); the default follows the paper.
* Eqs. (61)-(62) describe the dead-zone in terms of the damper velocity and
  voltage (from an energy-regenerative damper, ref. [32]) but never connect
  them to ``u``; we use the dead-zone (5)-(6) on the command ``u`` with
  Table 1's ``beta = 0.06``, ``theta+- = +-0.08``, which is what (60) states.
* The rate term (7) reads ``delta(u') = beta |u'| sign(u') = beta u'``,
  unbounded, while the text and Table 1 treat it as a bounded offset
  (``|delta| <= Delta_delta = 0.07``; (63) even replaces it by the constant
  ``2W``).  ``rate_term`` selects: ``"none"`` (default: 0.07 N is negligible
  against forces of hundreds of newtons), ``"bounded"``
  (``Delta_delta * tanh(u'/u_rate_width)``, the bounded reading) or
  ``"literal"`` (``beta * u'``).  The last two use ``ModelBuilder.input_rate``.
* Road excitation ``x0(t)`` (Fig. 6) is a closed-form CasADi expression of
  time generated deterministically from a seed (see :class:`RoadSpec`);
  ``x0'(t)`` is its exact time derivative (automatic differentiation).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from idkit.blocks import deadzone_slope_offset, saturation, smooth_sign
from idkit.errors import ModelError
from idkit.model import Model, ModelBuilder

__all__ = ["RoadSpec", "road_events", "road_expression", "road_numpy", "build", "SEAT_NUMBERS"]

#: Seat and driver numbers used by :func:`build` (documented in the module docstring).
SEAT_NUMBERS: dict[str, float] = {
    "m_s": 15.0, "k_s": 10000.0, "c_s": 200.0, "m_1": 60.0, "k_1": 50000.0, "c_1": 1200.0,
}


@dataclass(frozen=True)
class RoadSpec:
    """A seeded road (floor) displacement profile ``x0(t)`` (001 Fig. 6).

    Attributes
    ----------
    kind : {"bump", "step", "none"}
        ``bump``: the random bump road, a sum of ``n_events`` raised-cosine
        bumps ``h_i (1 - cos(2 pi (t - t_i)/w_i))/2`` on ``[t_i, t_i + w_i]``
        (C1, zero outside).  ``step``: the random step-wave road, a sum of
        smoothed steps ``(l_i - l_{i-1}) (1 + tanh((t - t_i)/rise))/2`` reaching
        random levels ``l_i``.  ``none``: ``x0 = 0``.
    seed : int
        Seed of ``numpy.random.default_rng``; the same seed gives the same road.
    t_final : float
        Events are placed in ``[t_start, t_final - width_max]`` [s].
    n_events : int
        Number of bumps or steps.
    amplitude : float
        Bump heights are ``U[amplitude/4, amplitude]``; step levels are
        ``U[-amplitude, amplitude]`` [m].
    width_min, width_max : float
        Bump durations ``U[width_min, width_max]`` [s].
    rise : float
        Step smoothing time constant [s].
    t_start : float
        No event before this time [s].
    """

    kind: str = "bump"
    seed: int = 1
    t_final: float = 10.0
    n_events: int = 6
    amplitude: float = 0.04
    width_min: float = 0.2
    width_max: float = 0.6
    rise: float = 0.05
    t_start: float = 0.5

    def __post_init__(self) -> None:
        if self.kind not in ("bump", "step", "none"):
            raise ModelError(f"road kind must be 'bump', 'step' or 'none', got {self.kind!r}")
        if not (0 < self.width_min <= self.width_max and self.rise > 0 and self.n_events >= 0):
            raise ModelError("road: need 0 < width_min <= width_max, rise > 0, n_events >= 0")
        if self.n_events and not self.t_start < self.t_final - self.width_max:
            raise ModelError("road: t_start must be before t_final - width_max")


def road_events(spec: RoadSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The seeded event times, heights/levels and widths of a road.

    Returns
    -------
    times, values, widths : ndarray
        Sorted event times [s]; bump heights or step levels [m]; bump widths [s].
    """
    rng = np.random.default_rng(spec.seed)
    n = spec.n_events if spec.kind != "none" else 0
    times = np.sort(rng.uniform(spec.t_start, spec.t_final - spec.width_max, n))
    if spec.kind == "bump":
        values = rng.uniform(spec.amplitude / 4, spec.amplitude, n)
    else:
        values = rng.uniform(-spec.amplitude, spec.amplitude, n)
    widths = rng.uniform(spec.width_min, spec.width_max, n)
    return times, values, widths


def road_expression(spec: RoadSpec, t: ca.SX) -> ca.SX:
    """``x0(t)`` as a closed-form CasADi expression of the time symbol ``t``."""
    times, values, widths = road_events(spec)
    out = 0 * t
    if spec.kind == "bump":
        for ti, hi, wi in zip(times, values, widths):
            inside = ca.logic_and(t >= ti, t <= ti + wi)
            out = out + ca.if_else(inside, hi * 0.5 * (1 - ca.cos(2 * np.pi * (t - ti) / wi)), 0.0)
    elif spec.kind == "step":
        prev = 0.0
        for ti, li in zip(times, values):
            out = out + (li - prev) * 0.5 * (1 + ca.tanh((t - ti) / spec.rise))
            prev = li
    return out


def road_numpy(spec: RoadSpec, t: np.ndarray) -> np.ndarray:
    """``x0(t)`` evaluated with numpy (an independent evaluation for tests and plots)."""
    t = np.asarray(t, dtype=float)
    times, values, widths = road_events(spec)
    out = np.zeros_like(t)
    if spec.kind == "bump":
        for ti, hi, wi in zip(times, values, widths):
            inside = (t >= ti) & (t <= ti + wi)
            out += np.where(inside, hi * 0.5 * (1 - np.cos(2 * np.pi * (t - ti) / wi)), 0.0)
    elif spec.kind == "step":
        prev = 0.0
        for ti, li in zip(times, values):
            out += (li - prev) * 0.5 * (1 + np.tanh((t - ti) / spec.rise))
            prev = li
    return out


def build(road: RoadSpec | None = None, tau: float | None = 0.1, rate_term: str = "none",
          semi_active: bool = False, u_rate_width: float = 1.0, x0: tuple[float, float, float, float] | None = None,
          **seat: float) -> Model:
    """Build the seat-suspension model of 001 eqs. (57)-(59).

    Parameters
    ----------
    road : RoadSpec, optional
        Floor excitation; default ``RoadSpec("none")`` (no excitation).
    tau : float or None
        Input delay [s] (Table 1: 0.1); ``None`` for a delay-free plant.
    rate_term : {"none", "bounded", "literal"}
        How to model delta(u') of eq. (7) (see the module docstring).
    semi_active : bool
        Restrict the damper force to dissipative values.
    u_rate_width : float
        Width of the smooth sign for ``rate_term="bounded"`` [units of u/s].
    x0 : tuple of 4 floats, optional
        Default initial state (xs, vs, x1, v1); Section 3.2 gives (0.035, 2.5)
        for (xs, vs).
    **seat : float
        Overrides of the nominal values in :data:`SEAT_NUMBERS`.

    Returns
    -------
    Model
        States ``xs, vs, x1, v1``; input ``u``; output ``xs``; signals
        ``F_MR`` (damper force), ``x0_road`` and ``x0_road_dot``.
    """
    road = road or RoadSpec("none")
    if rate_term not in ("none", "bounded", "literal"):
        raise ModelError(f"rate_term must be 'none', 'bounded' or 'literal', got {rate_term!r}")
    unknown = set(seat) - set(SEAT_NUMBERS)
    if unknown:
        raise ModelError(f"seat_mr: unknown options {sorted(unknown)}")
    nums = {**SEAT_NUMBERS, **{k: float(v) for k, v in seat.items()}}
    init = x0 if x0 is not None else (0.0, 0.0, 0.0, 0.0)
    b = ModelBuilder("seat_mr", description=__doc__ or "")
    xs = b.state("xs", unit="m", description="seat displacement x_s = x11 (59)", initial=init[0])
    vs = b.state("vs", unit="m/s", description="seat velocity x22 (59)", initial=init[1])
    x1 = b.state("x1", unit="m", description="driver displacement x_1 = x33 (59)", initial=init[2])
    v1 = b.state("v1", unit="m/s", description="driver velocity x44 (59)", initial=init[3])
    u = b.input("u", unit="-", description="control command u of (5); F_MR follows the dead-zone", delay=tau)
    m_s = b.parameter("m_s", nums["m_s"], lower=1.0, upper=200.0, unit="kg", description="seat mass (chosen)")
    k_s = b.parameter("k_s", nums["k_s"], lower=1e2, upper=1e6, unit="N/m", scale="log",
                      description="seat stiffness (chosen)")
    c_s = b.parameter("c_s", nums["c_s"], lower=0.0, upper=1e5, unit="N s/m", description="seat damping (chosen)")
    m_1 = b.parameter("m_1", nums["m_1"], lower=1.0, upper=300.0, unit="kg", description="driver mass (chosen)")
    k_1 = b.parameter("k_1", nums["k_1"], lower=1e2, upper=1e7, unit="N/m", scale="log",
                      description="torso stiffness (chosen)")
    c_1 = b.parameter("c_1", nums["c_1"], lower=0.0, upper=1e5, unit="N s/m", description="torso damping (chosen)")
    beta = b.parameter("beta", 0.06, lower=1e-6, upper=1e3, unit="N/-", description="dead-zone slope (5), Table 1")
    th_p = b.parameter("theta_plus", 0.08, lower=0.0, upper=1e6, unit="-", description="dead-zone right break (6)")
    th_m = b.parameter("theta_minus", -0.08, lower=-1e6, upper=0.0, unit="-", description="dead-zone left break (6)")
    d_delta = b.parameter("Delta_delta", 0.07, lower=0.0, upper=1e6, unit="N",
                          description="bound of delta(u') (7), Table 1")
    f_max = b.parameter("F_max", 1000.0, lower=1.0, upper=1e6, unit="N", description="maximum damper force")

    t = b.t
    xr = road_expression(road, t)
    vr = ca.jacobian(xr, t) if road.kind != "none" else 0 * t
    # dead-zone (5)-(6): beta*u + varphi(u)
    phi = deadzone_slope_offset(u, beta, th_p, th_m)
    if rate_term == "bounded":
        phi = phi + d_delta * smooth_sign(b.input_rate("u"), u_rate_width)
    elif rate_term == "literal":
        phi = phi + beta * b.input_rate("u")  # (7): beta |u'| sign(u') = beta u'
    force = saturation(phi, f_max)
    if semi_active:
        force = ca.if_else(force * (vs - vr) > 0, 0.0, force)
    # (57) and (59) (f22 of (59): the damping sign of (58) is a misprint)
    acc_s = (-k_s * (xs - xr) - c_s * (vs - vr) + k_1 * (x1 - xs) + c_1 * (v1 - vs) + force) / m_s
    acc_1 = (-k_1 * (x1 - xs) - c_1 * (v1 - vs)) / m_1
    b.ode("xs", vs)
    b.ode("vs", acc_s)
    b.ode("x1", v1)
    b.ode("v1", acc_1)
    b.output("y_xs", xs, unit="m", description="seat displacement")
    b.signal("F_MR", force)
    b.signal("x0_road", xr)
    b.signal("x0_road_dot", vr)
    return b.build()
