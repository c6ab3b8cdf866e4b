"""BNFTSMC-RBFNN for bilateral teleoperation with dead-zones and time-varying delays (paper 003).

Slave, Section 3.2 (eqs. 8-23)
    ``q_sr`` = the delayed master position ``q_m(t - d(t))`` through ``1/(1 + tau_f s)^2``
    (two filter states per joint give ``q_sr, q_sr'`` and ``q_sr''``);
    ``e_s = q_sr - q_s`` (8); surface ``xi_s = e_s' + Lambda_s e_s + lambda_s beta_s(e_s)`` (9)
    with the switching function (10); RBFNN (6)-(7); law (17)-(19)::

        tau_s = e_s + W_s^T Psi_s - tau_e + K_s xi_s + (a_s0 + a_s1 |e_s| + a_s2 |e_s'|) sign(xi_s)

    and the adaptive laws (20)-(23).
Master, Section 3.3 (eqs. 32-48)
    impedance model (32) ``P_r q_mr'' + Q_r q_mr' + G_r q_mr = tau_h - tau_e(t - d(t))``;
    ``e_m = q_mr - q_m`` (33); surface (34)-(35); law (42)-(44)::

        tau_m = e_m + W_m^T Psi_m - tau_h + K_m xi_m + (a_m0 + a_m1 |e_m| + a_m2 |e_m'|) sign(xi_m)

    and the adaptive laws (45)-(48).

Choices where the text is garbled or silent (also in design/teleop_bnftsmc.toml):

* (44) prints ``- tau_e``; (41)-(42) give ``- tau_h``, which is what cancels the human
  torque in ``V_m'``; we use ``- tau_h``.
* The master's ``rho_m`` of (35) is printed with ``epsilon^(sigma_s - 1)``; we use ``sigma_m``.
* Switching function (10)/(35): the branch ``xi_bar = 0`` has measure zero and, taken
  literally, would put the singular ``sig(e)^sigma`` back near ``e = 0``; we use
  ``beta(e) = sig(e)^sigma`` for ``|e| > epsilon`` and ``rho e + eta sig(e)^omega`` otherwise.
  With the paper's ``rho = (omega - sigma)/(omega - 1) eps^(sigma - 1)`` and
  ``eta = (sigma - 1)/(omega - 1) eps^(sigma - omega)`` the two branches agree in value
  (``rho eps + eta eps^omega = eps^sigma``) and in slope
  (``rho + eta omega eps^(omega - 1) = sigma eps^(sigma - 1)``) at ``|e| = eps``: beta is C^1.
  ``sigma, omega, epsilon`` are not given in Section 4 (see the design file).
* The law only needs ``beta`` (``beta'`` enters ``zeta`` inside ``Theta``, which the RBFNN
  approximates); ``beta'`` is provided by :func:`switching_derivative` for checks.
* RBFNN (7): Section 4 gives "5 nodes" and ``c = [-4 -2 0 1]`` (4 numbers).  We take the
  5 symmetric centres ``[-4, -2, 0, 2, 4]`` (the printed list lost "2 4" and gained "1");
  node ``k`` has the centre vector ``c_k (1, ..., 1)``, width ``v = 2``.  The network input
  is not stated; default ``x = (q, q')`` of the arm (``nn_input = "q_dq"``), alternative
  ``(e, e')``.  ``W`` is ``nodes x 2``: one output per joint.
* Adaptive gains: Section 4's "rho_si(0) = rho_mi(0) = 0.01 (i = 0, 1, 2)" is read as the
  initial estimates ``alpha_hat(0) = 0.01``; the rates ``varrho`` are not given (design file).
  ``alpha_hat`` is per joint (Assumption 1 read componentwise).
* ``tau_e`` in (19) and ``tau_h`` in (42) are measured torques: the controller holds its own
  copies ``p_e, q_e, h_amp`` of the environment and human-torque data (set equal to the
  plant's by the scenario).
* ``C_s, C_m`` of (13)/(38) are not given: ``V_s1' = e^T e' = -e^T Lambda e - e^T lambda beta(e)
  + e^T xi <= -e^T Lambda e + e^T xi`` because ``e beta(e) >= 0``, so (14) holds with any
  ``C <= Lambda``; the default is ``C = Lambda``.
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import casadi as ca

from idkit.certification.conditions import Condition, Ops
from idkit.controller import Controller, ControllerBuilder
from idkit.model import Model
from idkit.models.teleop_2dof import communication_delay, environment_torque

__all__ = ["build", "nftsmc_coefficients", "switching_function", "switching_derivative", "rbf_basis",
           "conditions", "rates_and_bounds", "inertia_bounds", "DEFAULT_GAINS", "DELAY_MIN", "DELAY_MAX"]

#: Bounds of d(t) = 0.2 + 0.02 sin 4t + 0.05 cos 7t (0.2 -/+ 0.07; the true range is inside).
DELAY_MIN, DELAY_MAX = 0.13, 0.27

#: Section 4's values (per joint where the paper gives diagonal matrices) and our choices for
#: the symbols it leaves out (sigma, omega, epsilon, varrho, C); see the design file.
DEFAULT_GAINS: dict[str, float] = {
    "Lambda_s1": 90.0, "Lambda_s2": 90.0, "Lambda_m1": 100.0, "Lambda_m2": 100.0,
    "lambda_s1": 1.0, "lambda_s2": 1.0, "lambda_m1": 1.0, "lambda_m2": 1.0,
    "K_s1": 19.0, "K_s2": 19.0, "K_m1": 22.0, "K_m2": 23.0,
    "sigma_s": 0.5, "omega_s": 1.5, "epsilon_s": 0.01,
    "sigma_m": 0.5, "omega_m": 1.5, "epsilon_m": 0.01,
    "v_s": 2.0, "v_m": 2.0, "gamma_s": 0.05, "gamma_m": 0.05, "mu": 1e-4,
    "varrho_s0": 0.01, "varrho_s1": 0.01, "varrho_s2": 0.01,
    "varrho_m0": 0.01, "varrho_m1": 0.01, "varrho_m2": 0.01,
    "tau_f": 0.002, "P_r1": 1.0, "P_r2": 1.0, "Q_r1": 0.0, "Q_r2": 0.0, "G_r1": 4.0, "G_r2": 4.0,
    "p_e": 1.0, "q_e": 1.5, "h_amp": 5.0,
}


def nftsmc_coefficients(sigma: Any, omega: Any, eps: Any, ops: Ops | None = None) -> tuple[Any, Any]:
    """``(rho, eta)`` of eq. (10)/(35) that make the switching function C^1 at ``|e| = eps``.

    ``rho = (omega - sigma)/(omega - 1) eps^(sigma - 1)``,
    ``eta = (sigma - 1)/(omega - 1) eps^(sigma - omega)``.
    Works on floats, CasADi SX, or arb balls (pass ``ops``).
    """
    if ops is not None:
        p1 = ops.exp((sigma - 1) * ops.log(eps))
        p2 = ops.exp((sigma - omega) * ops.log(eps))
    else:
        p1 = eps ** (sigma - 1)
        p2 = eps ** (sigma - omega)
    return (omega - sigma) / (omega - 1) * p1, (sigma - 1) / (omega - 1) * p2


def _sig(e: ca.SX, a: Any) -> ca.SX:
    """``sig(e)^a = |e|^a sign(e)``, finite at 0."""
    ae = ca.fabs(e)
    safe = ca.if_else(ae > 0, ae, 1.0)
    return ca.sign(e) * ca.if_else(ae > 0, safe**a, 0.0)


def switching_function(e: Any, sigma: Any, omega: Any, eps: Any, rho: Any, eta: Any) -> ca.SX:
    """beta(e) of eq. (10)/(35) (branch ``xi_bar != 0``; see module docstring), elementwise on a scalar.

    Parameters
    ----------
    e : SX
        Tracking error (scalar).
    sigma, omega : float or SX
        Exponents of the outer (``|e| > eps``: ``sig(e)^sigma``) and inner branches.
    eps : float or SX
        Switching threshold epsilon.
    rho, eta : float or SX
        Inner-branch coefficients (``rho e + eta sig(e)^omega``), from
        :func:`nftsmc_coefficients`.

    Returns
    -------
    SX
        The switching function value.
    """
    e = ca.SX(e)
    inner = rho * e + eta * _sig(e, omega)
    return ca.if_else(ca.fabs(e) > eps, _sig(e, sigma), inner)


def switching_derivative(e: Any, de: Any, sigma: Any, omega: Any, eps: Any, rho: Any, eta: Any) -> ca.SX:
    """beta'(e) of eq. (10)/(35): ``sigma |e|^(sigma-1) e'`` outside, ``(rho + eta omega |e|^(omega-1)) e'`` inside.

    Parameters
    ----------
    e, de : SX
        Tracking error and its time derivative.
    sigma, omega, eps, rho, eta : float or SX
        As in :func:`switching_function`.

    Returns
    -------
    SX
        Time derivative of the switching function.
    """
    e = ca.SX(e)
    ae = ca.fabs(e)
    safe = ca.if_else(ae > 0, ae, 1.0)
    outer = sigma * safe ** (sigma - 1) * de
    inner = (rho + eta * omega * ca.if_else(ae > 0, safe ** (omega - 1), 0.0)) * de
    return ca.if_else(ae > eps, outer, inner)


def rbf_basis(x: ca.SX, centres: Sequence[float], width: Any) -> ca.SX:
    """Gaussian basis vector Psi of eq. (7): ``exp(-||x - c_k 1||^2 / v^2)``, one entry per centre.

    Parameters
    ----------
    x : SX
        Network input vector.
    centres : sequence of float
        Scalar centres ``c_k`` (each repeated across the input vector).
    width : float or SX
        Width ``v``.

    Returns
    -------
    SX
        Column vector of ``len(centres)`` activations.
    """
    x = ca.SX(x)
    return ca.vertcat(*[ca.exp(-ca.sumsqr(x - c) / width**2) for c in centres])


def build(plant: Model, *, centres: Sequence[float] = (-4.0, -2.0, 0.0, 2.0, 4.0), nn_input: str = "q_dq",
          alpha0: float = 0.01, rho_eta: Mapping[str, float] | None = None, name: str = "bnftsmc") -> Controller:
    """Build the master and slave BNFTSMC-RBFNN controller of paper 003.

    Parameters
    ----------
    plant : Model
        The ``teleop_2dof`` plant.
    centres : sequence of float
        RBF centres (one node per centre; the centre vector is ``c_k (1, 1, 1, 1)``).
    nn_input : {"q_dq", "e_de"}
        RBFNN input: the arm's ``(q, q')`` or the tracking errors ``(e, e')``.
    alpha0 : float
        Initial value of every ``alpha_hat`` (Sec. 4: 0.01).
    rho_eta : mapping, optional
        Explicit ``rho_s, eta_s, rho_m, eta_m``; by default the C^1 values of (10)/(35)
        computed from the nominal sigma, omega, epsilon.
    name : str
        Controller name.

    Returns
    -------
    Controller
        Gains as in :data:`DEFAULT_GAINS` plus ``rho_s, eta_s, rho_m, eta_m``.
    """
    if nn_input not in ("q_dq", "e_de"):
        raise ValueError(f"nn_input must be 'q_dq' or 'e_de', got {nn_input!r}")
    cb = ControllerBuilder(name, plant, description=__doc__ or "")
    t = cb.t
    G: dict[str, ca.SX] = {}
    for k, v in DEFAULT_GAINS.items():
        lower = -10.0 if k == "q_e" else 0.0
        G[k] = cb.gain(k, v, lower=lower, description=f"003 Sec. 4 / design file: {k}")
    re = dict(rho_eta or {})
    for side in ("s", "m"):
        rho_n, eta_n = nftsmc_coefficients(DEFAULT_GAINS[f"sigma_{side}"], DEFAULT_GAINS[f"omega_{side}"],
                                           DEFAULT_GAINS[f"epsilon_{side}"])
        G[f"rho_{side}"] = cb.gain(f"rho_{side}", re.get(f"rho_{side}", rho_n),
                                   description="eq. (10)/(35) rho (C^1 value by default)")
        G[f"eta_{side}"] = cb.gain(f"eta_{side}", re.get(f"eta_{side}", eta_n),
                                   description="eq. (10)/(35) eta (C^1 value by default)")
    x = {n: plant.state(n) for n in plant.state_names}
    d = lambda tt: communication_delay(tt)  # noqa: E731  (Section 4)

    # communication channel: slave reads q_m(t - d), master reads tau_e(t - d)
    qm_del = [cb.delayed(x[f"q_m{j}"], d, name=f"q_m{j}_delayed", tau_min=DELAY_MIN, tau_max=DELAY_MAX)
              for j in (1, 2)]
    qs_vec = ca.vertcat(x["q_s1"], x["q_s2"])
    tau_e_now = environment_torque(qs_vec, G["p_e"], G["q_e"])  # measured contact torque (57)
    tau_e_del = [cb.delayed(tau_e_now[j - 1], d, name=f"tau_e{j}_delayed", tau_min=DELAY_MIN, tau_max=DELAY_MAX)
                 for j in (1, 2)]

    tau_h = G["h_amp"] * ca.cos(t)
    refs: dict[str, list[ca.SX]] = {}
    # slave reference filter E_f(s) = 1/(1 + tau_f s)^2 on q_m(t - d)   (Sec. 3.2)
    for j in (1, 2):
        r = cb.state(f"q_sr{j}", initial=0.1, unit="rad", description="slave reference (filtered delayed q_m)")
        dr = cb.state(f"dq_sr{j}", initial=0.0, unit="rad/s")
        ddr = (qm_del[j - 1] - r - 2 * G["tau_f"] * dr) / G["tau_f"] ** 2
        cb.ode(f"q_sr{j}", dr)
        cb.ode(f"dq_sr{j}", ddr)
        refs[f"s{j}"] = [r, dr, ddr]
    # master impedance model (32)
    for j in (1, 2):
        r = cb.state(f"q_mr{j}", initial=0.1, unit="rad", description="master reference, impedance model (32)")
        dr = cb.state(f"dq_mr{j}", initial=0.1, unit="rad/s")
        ddr = (tau_h - tau_e_del[j - 1] - G[f"Q_r{j}"] * dr - G[f"G_r{j}"] * r) / G[f"P_r{j}"]
        cb.ode(f"q_mr{j}", dr)
        cb.ode(f"dq_mr{j}", ddr)
        refs[f"m{j}"] = [r, dr, ddr]

    for side in ("s", "m"):
        eq = {"s": ("8", "9", "19", "20", "21"), "m": ("33", "34", "44", "45", "46")}[side]
        e = [refs[f"{side}{j}"][0] - x[f"q_{side}{j}"] for j in (1, 2)]          # (8)/(33)
        de = [refs[f"{side}{j}"][1] - x[f"dq_{side}{j}"] for j in (1, 2)]
        sg, om, ep = G[f"sigma_{side}"], G[f"omega_{side}"], G[f"epsilon_{side}"]
        xi = []
        for j in (1, 2):
            beta = switching_function(e[j - 1], sg, om, ep, G[f"rho_{side}"], G[f"eta_{side}"])  # (10)/(35)
            xi.append(de[j - 1] + G[f"Lambda_{side}{j}"] * e[j - 1] + G[f"lambda_{side}{j}"] * beta)  # (9)/(34)
        if nn_input == "q_dq":
            nn_x = ca.vertcat(x[f"q_{side}1"], x[f"q_{side}2"], x[f"dq_{side}1"], x[f"dq_{side}2"])
        else:
            nn_x = ca.vertcat(*e, *de)
        psi = rbf_basis(nn_x, centres, G[f"v_{side}"])                              # (7)
        W = [[cb.state(f"W_{side}{k}_{j}", initial=0.0, description=f"RBFNN weight (eq. {eq[3]})")
              for j in (1, 2)] for k in range(len(centres))]
        ah = [[cb.state(f"alpha_{side}{i}_{j}", initial=alpha0, description=f"adaptive bound (eq. {eq[4]}+)")
               for j in (1, 2)] for i in range(3)]
        ext = -tau_e_now if side == "s" else -ca.vertcat(tau_h, tau_h)
        for j in (1, 2):
            nn_out = sum(W[k][j - 1] * psi[k] for k in range(len(centres)))
            bound = ah[0][j - 1] + ah[1][j - 1] * ca.fabs(e[j - 1]) + ah[2][j - 1] * ca.fabs(de[j - 1])
            law = (e[j - 1] + nn_out + ext[j - 1]                                  # (17)/(42)
                   + G[f"K_{side}{j}"] * xi[j - 1] + bound * ca.sign(xi[j - 1]))   # (18)/(43)
            cb.law(f"tau_{side}{j}", law)                                          # (19)/(44)
            gam, mu = G[f"gamma_{side}"], G["mu"]
            for k in range(len(centres)):                                          # (20)/(45)
                cb.ode(f"W_{side}{k}_{j}", gam * (psi[k] * xi[j - 1] - mu * W[k][j - 1]))
            axi = ca.fabs(xi[j - 1])
            regress = [axi, ca.fabs(e[j - 1]) * axi, ca.fabs(de[j - 1]) * axi]    # (21)-(23)/(46)-(48)
            for i in range(3):
                rate = G[f"varrho_{side}{i}"]
                cb.ode(f"alpha_{side}{i}_{j}", rate * (regress[i] - mu * ah[i][j - 1]))
            cb.signal(f"e_{side}{j}", e[j - 1])
            cb.signal(f"xi_{side}{j}", xi[j - 1])
            cb.signal(f"nn_{side}{j}", nn_out)
    for j in (1, 2):
        # coordination error through the channel (the slave against the delayed master)
        cb.signal(f"q_s{j}_minus_delayed_q_m{j}", x[f"q_s{j}"] - qm_del[j - 1])
    cb.signal("d", communication_delay(t))
    return cb.build()


# --------------------------------------------------------------------------------------------
# conditions
# --------------------------------------------------------------------------------------------
_EQ = {"s": {"surface": "eq9", "switch": "eq10", "C": "eq13", "K": "eq18", "adapt": "eq20",
             "rate": "eq29", "set": "eq31"},
       "m": {"surface": "eq34", "switch": "eq35", "C": "eq38", "K": "eq43", "adapt": "eq45",
             "rate": "eq54", "set": "eq56"}}

#: Relative tolerance of the C^0/C^1 checks: an equality of transcendental numbers cannot be
#: proved by ball arithmetic, so we prove ``|gap| < 1e-9 * |reference|``.
C1_RTOL = 1e-9


def inertia_bounds(v: Mapping[str, Any], side: str, ops: Ops) -> tuple[Any, Any]:
    """Rigorous bounds ``(b1, b2)`` with ``b1 I <= P(q) <= b2 I`` for all q (Property 2).

    Parameters
    ----------
    v : mapping
        Values (floats or arb balls) of ``m_<side>1, m_<side>2, l_<side>1, l_<side>2``.
    side : {"s", "m"}
        Slave or master arm.
    ops : Ops
        Arithmetic namespace (:data:`idkit.certification.conditions.FLOAT` or ``ARB``).

    ``P = [[a + 2 b c, e + b c], [e + b c, e]]`` with ``c = cos q2``: ``lambda_max <= trace
    <= a + e + 2 b`` and ``lambda_min = det / lambda_max >= (a e - e^2 - b^2) / (a + e + 2 b)``.
    """
    m1, m2, l1, l2 = v[f"m_{side}1"], v[f"m_{side}2"], v[f"l_{side}1"], v[f"l_{side}2"]
    lc1, lc2 = l1 / 2, l2 / 2
    i1, i2 = m1 * l1 * l1 / 12, m2 * l2 * l2 / 12
    a = m1 * lc1 * lc1 + i1 + m2 * l1 * l1 + m2 * lc2 * lc2 + i2
    b = m2 * l1 * lc2
    c = m2 * lc2 * lc2 + i2
    top = a + c + 2 * b
    return (a * c - c * c - b * b) / top, top


def rates_and_bounds(v: Mapping[str, Any], side: str, ops: Ops) -> dict[str, Any]:
    """Rates ``b_1`` and bounds ``b_2`` of (29)/(54), as printed and as re-derived, and the radius of (31)/(56).

    Parameters
    ----------
    v : mapping
        Values of the gains, rates, arm data and assumed bounds of that side.
    side : {"s", "m"}
        Slave or master.
    ops : Ops
        Arithmetic namespace (floats or arb balls).

    Re-derivation (from (28)/(53) with the two Young inequalities the paper lists, and
    ``V = e^T e/2 + xi^T P xi/2 + W~^T W~/(2 gamma) + sum alpha~^2/(2 varrho)``)::

        b_1 = min(2 min C, 2 min K / b_2(P), mu gamma, mu varrho_0, mu varrho_1, mu varrho_2)
        b_2 = mu/2 (||W||^2 + sum_joints sum_i alpha_i^2)

    The paper prints ``b_1 = min(2||C||, 2||K||, mu alpha_0, mu alpha_1, mu alpha_2)`` (alpha
    where the adaptation rates varrho belong, no ``mu gamma`` term, no inertia bound) and, for
    the slave, ``b_2`` without the factor ``mu``; for the master without ``||W||^2``.
    Since ``V >= |e|^2/2``, the ultimate set (31)/(56) gives ``|e| <= sqrt(2 b_2 / b_1)``.
    ``||W||`` and ``alpha_i`` are the unknown ideal weights and bounds of Assumption 1; the
    design file supplies assumed values (``alpha_0 >= sup|Delta|`` at least).
    """
    _, pmax = inertia_bounds(v, side, ops)
    cmin = ops.min(v[f"C_{side}1"], v[f"C_{side}2"])
    kmin = ops.min(v[f"K_{side}1"], v[f"K_{side}2"])
    mu = v["mu"]
    b1 = ops.min(2 * cmin, 2 * kmin / pmax, mu * v[f"gamma_{side}"], mu * v[f"varrho_{side}0"],
                 mu * v[f"varrho_{side}1"], mu * v[f"varrho_{side}2"])
    asq = 2 * (v[f"alpha_{side}0"] ** 2 + v[f"alpha_{side}1"] ** 2 + v[f"alpha_{side}2"] ** 2)  # two joints
    wsq = v[f"W_{side}_norm"] ** 2
    b2 = mu / 2 * (wsq + asq)
    cmax = ops.max(v[f"C_{side}1"], v[f"C_{side}2"])
    kmax = ops.max(v[f"K_{side}1"], v[f"K_{side}2"])
    b1_paper = ops.min(2 * cmax, 2 * kmax, mu * v[f"alpha_{side}0"], mu * v[f"alpha_{side}1"],
                       mu * v[f"alpha_{side}2"])
    b2_paper = (wsq + asq) / 2 if side == "s" else mu * asq / 2
    return {"b1": b1, "b2": b2, "radius": ops.sqrt(2 * b2 / b1), "b1_paper": b1_paper, "b2_paper": b2_paper}


def _pow(ops: Ops, x: Any, a: Any) -> Any:
    return ops.exp(a * ops.log(x))


def conditions(side: str) -> list[Condition]:
    """The paper's conditions for the slave (``side="s"``) or the master (``"m"``), with derived ones.

    Ids name the equations: ``eq10.*``/``eq35.*`` switching function, ``eq9``/``eq34``
    surface gains, ``eq13``/``eq38`` C, ``eq18``/``eq43`` K, ``eq20``/``eq45`` adaptation
    constants, ``eq29``/``eq54`` rate, ``prop2`` inertia bounds.
    """
    q = _EQ[side]
    s = side

    def sw(v: Mapping[str, Any], ops: Ops) -> tuple[Any, Any, Any, Any, Any]:
        return v[f"sigma_{s}"], v[f"omega_{s}"], v[f"epsilon_{s}"], v[f"rho_{s}"], v[f"eta_{s}"]

    def c0(v: Mapping[str, Any], ops: Ops) -> Any:
        sg, om, ep, rho, eta = sw(v, ops)
        ref = _pow(ops, ep, sg)
        gap = rho * ep + eta * _pow(ops, ep, om) - ref
        return ops.const("1e-9") * ref - ops.abs(gap)

    def c1(v: Mapping[str, Any], ops: Ops) -> Any:
        sg, om, ep, rho, eta = sw(v, ops)
        ref = sg * _pow(ops, ep, sg - 1)
        gap = rho + eta * om * _pow(ops, ep, om - 1) - ref
        return ops.const("1e-9") * ref - ops.abs(gap)

    def ebeta(v: Mapping[str, Any], ops: Ops) -> Any:
        sg, om, ep, rho, eta = sw(v, ops)
        return ops.min(rho, rho + eta * _pow(ops, ep, om - 1))

    sw_vars = (f"sigma_{s}", f"omega_{s}", f"epsilon_{s}", f"rho_{s}", f"eta_{s}")
    arm = tuple(f"{k}_{s}{j}" for k in ("m", "l") for j in (1, 2))
    rate_vars = (f"C_{s}1", f"C_{s}2", f"K_{s}1", f"K_{s}2", "mu", f"gamma_{s}", f"varrho_{s}0",
                 f"varrho_{s}1", f"varrho_{s}2", f"alpha_{s}0", f"alpha_{s}1", f"alpha_{s}2", f"W_{s}_norm") + arm
    sw_eq = q["switch"]
    out = [
        Condition(f"{sw_eq}.sigma_range", f"0 < sigma_{s} < 1",
                  lambda v, ops: ops.min(v[f"sigma_{s}"], 1 - v[f"sigma_{s}"]), True,
                  f"003 below eq. ({sw_eq[2:]})", (f"sigma_{s}",)),
        Condition(f"{sw_eq}.omega_range", f"1 < omega_{s} < 2",
                  lambda v, ops: ops.min(v[f"omega_{s}"] - 1, 2 - v[f"omega_{s}"]), True,
                  f"003 below eq. ({sw_eq[2:]})", (f"omega_{s}",)),
        Condition(f"{sw_eq}.epsilon_positive", f"epsilon_{s} > 0", lambda v, ops: v[f"epsilon_{s}"], True,
                  f"003 below eq. ({sw_eq[2:]})", (f"epsilon_{s}",)),
        Condition(f"{sw_eq}.c0_continuity",
                  f"rho_{s} eps + eta_{s} eps^omega = eps^sigma (|gap| < 1e-9 eps^sigma)", c0, True,
                  "derived: value continuity of beta at |e| = epsilon; holds identically for the paper's "
                  "rho, eta: ((omega - sigma) + (sigma - 1))/(omega - 1) = 1", sw_vars),
        Condition(f"{sw_eq}.c1_continuity",
                  f"rho_{s} + eta_{s} omega eps^(omega-1) = sigma eps^(sigma-1) (|gap| < 1e-9 ref)", c1, True,
                  "derived: slope continuity of beta at |e| = epsilon; holds identically for the paper's "
                  "rho, eta: ((omega - sigma) + omega (sigma - 1))/(omega - 1) = sigma", sw_vars),
        Condition(f"{sw_eq}.e_beta_nonneg", f"min(rho_{s}, rho_{s} + eta_{s} eps^(omega-1)) > 0", ebeta, True,
                  "derived: e beta(e) >= 0 on |e| <= eps, used for V1' <= -e^T C e + e^T xi with C <= Lambda "
                  "(for the paper's values rho + eta eps^(omega-1) = eps^(sigma-1))", sw_vars),
        Condition(f"{q['surface']}.Lambda_pd", f"Lambda_{s} = diag > 0",
                  lambda v, ops: ops.min(v[f"Lambda_{s}1"], v[f"Lambda_{s}2"]), True,
                  f"003 eq. ({q['surface'][2:]})", (f"Lambda_{s}1", f"Lambda_{s}2")),
        Condition(f"{q['surface']}.lambda_nonneg", f"lambda_{s} = diag >= 0",
                  lambda v, ops: ops.min(v[f"lambda_{s}1"], v[f"lambda_{s}2"]), False,
                  "derived: needed with e beta(e) >= 0", (f"lambda_{s}1", f"lambda_{s}2")),
        Condition(f"{q['C']}.C_pd", f"C_{s} = diag > 0",
                  lambda v, ops: ops.min(v[f"C_{s}1"], v[f"C_{s}2"]), True,
                  f"003 eq. ({q['C'][2:]}), C = C^T > 0", (f"C_{s}1", f"C_{s}2")),
        Condition(f"{q['C']}.C_le_Lambda", f"C_{s} <= Lambda_{s}",
                  lambda v, ops: ops.min(v[f"Lambda_{s}1"] - v[f"C_{s}1"], v[f"Lambda_{s}2"] - v[f"C_{s}2"]),
                  False, "derived: (14) follows from the surface (9)/(34) only if C <= Lambda",
                  (f"C_{s}1", f"C_{s}2", f"Lambda_{s}1", f"Lambda_{s}2")),
        Condition(f"{q['K']}.K_pd", f"K_{s} = diag > 0",
                  lambda v, ops: ops.min(v[f"K_{s}1"], v[f"K_{s}2"]), True,
                  f"003 eq. ({q['K'][2:]}) and b_1 of ({q['rate'][2:]})", (f"K_{s}1", f"K_{s}2")),
        Condition(f"{q['adapt']}.constants_positive", f"gamma_{s}, mu, varrho_{s}i > 0",
                  lambda v, ops: ops.min(v[f"gamma_{s}"], v["mu"], v[f"varrho_{s}0"], v[f"varrho_{s}1"],
                                         v[f"varrho_{s}2"]), True,
                  f"003 below eq. ({int(q['adapt'][2:]) + 3})",
                  (f"gamma_{s}", "mu", f"varrho_{s}0", f"varrho_{s}1", f"varrho_{s}2")),
        Condition(f"prop2.inertia_bounds_{s}", f"b_1 I <= P_{s}(q) with b_1 > 0",
                  lambda v, ops: inertia_bounds(v, s, ops)[0], True,
                  "003 Property 2, with rigorous bounds over all q for the uniform-rod arm", arm),
        Condition(f"{q['rate']}.b1_positive", f"b_{s}1 > 0 (re-derived rate)",
                  lambda v, ops: rates_and_bounds(v, s, ops)["b1"], True,
                  f"003 eq. ({q['rate'][2:]}), rate re-derived (see rates_and_bounds)", rate_vars),
    ]
    return out
