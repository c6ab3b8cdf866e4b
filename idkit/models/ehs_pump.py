"""Pump-controlled electro-hydraulic system (paper 004), physical and control-oriented forms.

Truong & Ahn style PEHS of 004 Section 2: a single-rod cylinder (Table 2:
``A1 = 1.9635e-3 m^2``, ``A2 = 1.2566e-3 m^2``, stroke ``d_f = 0.3 m``) driven
by a bidirectional gear pump whose speed follows the input voltage,
``w = K_dr u`` (11), with check valve / directional valve supplement flows
(6) and laminar leakages (8).

Two forms share **one** parameter set (declared once in
:func:`declare_parameters`):

``form="physical"`` -- states ``x1 = x, x2 = v, p1 = P1, p2 = P2`` (eqs. 1-11,
Assumption 1, 14-16); both forms have the outputs ``x, v, P1, P2`` (the
measured signals of Section 4, the columns of a log)::

    M v' = A1 P1 - A2 P2 - (b1 x + b23 v + b4 tanh_l2(v) + F_d(t))          (1), (14)-(16)
    P1'  = beta_e / (V10 + A1 x) * (Q1 - A1 v - C_cli (P1 - P2))             (2)
    P2'  = beta_e / (V20 - A2 x) * (Q2 + A2 v + C_cli (P1 - P2))             (2)
    Q1   = Q_p + v (A1 - A2) sm(-v)          (3), (4), (6): Q1 = Q1p - Q1d
    Q2   = -Q_p + v (A1 - A2) sm(v)          (3), (4), (6): Q2 = Q2p + Q5c
    Q_p  = D1 w + C_cpil w',  w = K_dr u     (4), (8), (11) with (5) and delta_p = 0

``form="control"`` -- states ``x1 = x, x2 = v, x3 = A1 P1 - A2 P2, dP = P1 - P2``
(12)-(13)/(17)::

    x1' = x2,   f0 x2' = x3 + f1 - F_d(t),   f4 x3' = f2 + f3 u

with ``f0 = M``, ``f1 = -(b1 x1 + b23 x2 + b4 tanh_l2(x2))`` (16),
``f2, f3, f4`` of (13) and the linear-in-parameter split of Appendix C
(44)-(48) available from :func:`linear_split` / :func:`lip_terms`.  The
fourth state ``dP`` is not in the paper: ``f2`` depends on ``P1 - P2``
(leakage), so (12) is not closed in ``x1, x2, x3``; the paper measures both
pressures.  We complete the state with ``dP`` whose rate is the physical
``P1' - P2'`` (the map ``(P1, P2) -> (x3, dP)`` is invertible because
``A1 != A2``), so the control form is the physical model in other
coordinates; the tests check this at random points.

Parameters (nominal values are the values 004 **identified** in Section 4;
bounds are Table 3's ranges; Table 2 values are known constants)::

    A1 = 1.9635e-3 m^2, A2 = 1.2566e-3 m^2, d_f = 0.3 m, K_dr = 5 rev/(V s)   Table 2
    M = 9.32 kg             [0.8, 50]          Xi_0
    b1 = 6.6 N/m            [2, 100]           Xi_1(1)
    b23 = 258 N s/m         [10, 3000]         Xi_1(2) = b2 + b3
    b4 = 532 N              [50, 700]          Xi_1(3)
    V10 = 4.375e-4 m^3      [3.1e-4, 4.9e-4]   Xi_2(1)
    V20 = 2.88e-4 m^3       [2.2e-4, 4.2e-4]   Xi_2(2)
    C_cli = 1.51e-10 m^3/(s Pa)   [5e-11, 1.6e-10]   Xi_2(3)
    C_cpil = 2.4e-16 m^3 s/rev    [3e-18, 1.2e-15]   Xi_2(4) = 4 pi^2 C_pLi J_HP / (eta_v D)
    D1 = 5.83e-7 m^3/rev    [1e-7, 5.5e-5]     Xi_3 = eta_v D + T_fHP 4 pi^2 C_pLi / (eta_v D)
    beta_e = 5.34e8 Pa      [5e7, 1.4993e9]    Xi_4 = 1/beta_e in [6.67e-10, 2e-8]

Choices where the text is garbled, inconsistent or silent:

* (2) prints ``P1 = beta/(V10 + A1 xdot) (...)``: it is ``P1' = beta/(V10 + A1 x) (...)``
  (chamber volume depends on position); likewise for ``P2``.  (1) prints ``M xdot``
  for ``M xddot``.
* (3) writes ``Q2 = Q2p + Q2d - Q2r`` but the text and (6) define the charging
  flow ``Q5c`` of check valve c5; we read ``Q2 = Q2p + Q5c``.  Relief flows
  ``Q1r = Q2r = 0`` (normal working condition).  External leakages are zero (5).
* (8) prints ``J_HP w + T_JHP w``; the torque balance gives ``J_HP w' + T_fHP w``.
  With ``delta_p = 0`` the pump flow is ``Q_p = D1 w + C_cpil w'`` where ``D1`` and
  ``C_cpil`` are the lumps of (47) and Section 4; ``eta_v, D, C_pLi, J_HP,
  T_fHP`` enter only through them, so only the lumps are parameters.
  (13)'s ``f3`` prints ``C_cli`` inside ``D1``; (47) prints ``C_pLi``, which is
  what the derivation gives (pump leakage): we follow (47).
* ``tanh`` of (16) is defined as ``(1 - e^{-l2 z})/(1 + e^{-l2 z}) = tanh(l2 z / 2)``;
  Appendix C writes ``tanh(x2)`` for the same function, which is the standard
  ``tanh`` (``lam2 = 2 s/m``, the default): Section 4 identified
  ``b4 = 532 N`` with that regressor, and the plant's truth is that
  identification.  ``lam1`` (sm, eq. 7) is not given: default
  ``lam1 = 1000 s/m`` (the check valve switches within about +-2 mm/s).  Both
  are build options, not parameters.  (A steep friction, e.g. ``lam2 = 200``,
  multiplies the regressor ``tanh`` of the ``b4`` update by up to 100 and
  destabilises the IBS loop with Section 4's rates in the multi-step run.)
* Appendix C (46): with ``V1 = V10 + A1 x1`` and ``V2 = V20 - A2 x1`` the
  coefficients of ``V10`` and ``V20`` in ``f2`` are
  ``Y21 = -x2 (A2^2 + A2 (A1 - A2) sm(x2))`` and
  ``Y22 = -x2 (A1^2 - A1 (A1 - A2) sm(-x2))`` (the printed parentheses put
  ``sm`` outside), and the remaining position terms are
  ``nu2 = A1 A2 (A1 - A2) x1 x2 (1 - sm(x2) - sm(-x2))``, identically zero for
  the logistic ``sm`` (the printed ``nu2`` drops the cancelling term of the
  first product).  We keep ``nu2`` as written so that ``Xi^T Y + nu == f``
  exactly whatever ``sm``.
* Pressures are gauge pressures [Pa]; the model has no cavitation floor (the
  check valve flow (6) depends on velocity only).
* ``input_rate``: the ``C_cpil w'`` term needs ``w' = K_dr u'``.  With
  ``input_rate=True`` (default) the model reads the input rate (exact, from
  the simulator).  In closed loop the laws read ``P1, P2``, whose rates then
  depend on ``u'``: an algebraic loop the simulator rejects, so the closed-loop
  scenarios build the plant with ``input_rate=False``.  At the identified
  values the term is below 1e-6 of the pump flow ``D1 w`` for
  ``|u'| < 1e4 V/s``.  ``C_cpil`` stays in the parameter set (unused then;
  fix it when identifying).
* External load ``F_d(t)``: option ``load`` (a :class:`~idkit.references.ReferenceSpec`
  in newtons) adds a time-varying force to ``F_ext`` (14), used for the
  varying-load multi-step experiment (Fig. 20 is not available; the profile
  is chosen in the design file).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import casadi as ca

from idkit.blocks import log_sigmoid
from idkit.errors import ModelError
from idkit.model import Model, ModelBuilder
from idkit.references import ReferenceSpec, reference_expression

__all__ = [
    "IDENTIFIED", "TABLE2", "TABLE3_RANGES", "PARAMETER_SPECS", "LinearTerm",
    "declare_parameters", "friction_tanh", "control_functions", "lip_terms", "linear_split",
    "chamber_rates", "build",
]

#: Table 2 (manufacturer data): known constants.
TABLE2: dict[str, float] = {"d_f": 0.3, "A1": 1.9635e-3, "A2": 1.2566e-3, "D": 4e-6, "K_dr": 5.0}

#: Section 4's identified values (the truth of synthetic data).
IDENTIFIED: dict[str, float] = {
    "M": 9.32, "b1": 6.6, "b23": 258.0, "b4": 532.0, "V10": 4.375e-4, "V20": 2.88e-4,
    "C_cli": 1.51e-10, "C_cpil": 2.4e-16, "beta_e": 5.34e8, "D1": 5.83e-7,
}

#: Table 3 ranges, per model parameter (beta_e from Xi_4 = 1/beta_e in [6.67e-10, 2e-8]).
TABLE3_RANGES: dict[str, tuple[float, float]] = {
    "M": (0.8, 50.0), "b1": (2.0, 100.0), "b23": (10.0, 3000.0), "b4": (50.0, 700.0),
    "V10": (3.1e-4, 4.9e-4), "V20": (2.2e-4, 4.2e-4), "C_cli": (5e-11, 1.6e-10),
    "C_cpil": (3e-18, 1.2e-15), "D1": (1e-7, 5.5e-5), "beta_e": (1.0 / 2e-8, 1.0 / 6.67e-10),
}

#: (name, nominal, lower, upper, unit, scale, description), declared once for both forms.
PARAMETER_SPECS: tuple[tuple[str, float, float, float, str, str, str], ...] = (
    ("A1", TABLE2["A1"], 1.9e-3, 2.0e-3, "m^2", "lin", "bore area, Table 2"),
    ("A2", TABLE2["A2"], 1.2e-3, 1.3e-3, "m^2", "lin", "rod-side annulus area, Table 2"),
    ("d_f", TABLE2["d_f"], 0.29, 0.31, "m", "lin", "stroke length, Table 2, eqs. 9-10"),
    ("K_dr", TABLE2["K_dr"], 4.0, 6.0, "rev/(V s)", "lin", "driver gain w = K_dr u, eq. 11, Table 2"),
    ("M", IDENTIFIED["M"], *TABLE3_RANGES["M"], "kg", "log", "moving mass f0 = Xi_0 (44), Section 4"),
    ("b1", IDENTIFIED["b1"], *TABLE3_RANGES["b1"], "N/m", "log", "load stiffness, eq. 14, Xi_1(1)"),
    ("b23", IDENTIFIED["b23"], *TABLE3_RANGES["b23"], "N s/m", "log",
     "load damping + viscous friction b2 + b3, eqs. 14-16, Xi_1(2)"),
    ("b4", IDENTIFIED["b4"], *TABLE3_RANGES["b4"], "N", "log", "static friction amplitude, eq. 15, Xi_1(3)"),
    ("V10", IDENTIFIED["V10"], *TABLE3_RANGES["V10"], "m^3", "lin", "chamber-1 volume at x = 0, eq. 10, Xi_2(1)"),
    ("V20", IDENTIFIED["V20"], *TABLE3_RANGES["V20"], "m^3", "lin", "chamber-2 volume at x = 0, eq. 10, Xi_2(2)"),
    ("C_cli", IDENTIFIED["C_cli"], *TABLE3_RANGES["C_cli"], "m^3/(s Pa)", "log",
     "cylinder internal leakage, eq. 8, Xi_2(3)"),
    ("C_cpil", IDENTIFIED["C_cpil"], *TABLE3_RANGES["C_cpil"], "m^3 s/rev", "log",
     "pump inertia leakage lump 4 pi^2 C_pLi J_HP/(eta_v D), Xi_2(4)"),
    ("D1", IDENTIFIED["D1"], *TABLE3_RANGES["D1"], "m^3/rev", "log",
     "effective displacement eta_v D + T_fHP 4 pi^2 C_pLi/(eta_v D), Xi_3 (47)"),
    ("beta_e", IDENTIFIED["beta_e"], *TABLE3_RANGES["beta_e"], "Pa", "log",
     "effective bulk modulus, Xi_4 = 1/beta_e (48)"),
)


def declare_parameters(b: ModelBuilder) -> dict[str, ca.SX]:
    """Declare the shared EHS parameter set on ``b``; return ``{name: symbol}``.

    Both forms call this, so they carry the same names, nominal values (the
    identified values of Section 4), bounds (Table 3), units and scales.
    """
    return {n: b.parameter(n, nom, lower=lo, upper=hi, unit=unit, scale=sc, description=desc)  # type: ignore[arg-type]
            for n, nom, lo, hi, unit, sc, desc in PARAMETER_SPECS}


def friction_tanh(v: Any, lam2: float) -> ca.SX:
    """The paper's ``tanh`` of (16): ``(1 - e^{-lam2 v})/(1 + e^{-lam2 v}) = tanh(lam2 v / 2)``."""
    return ca.tanh(0.5 * lam2 * v)


@dataclass(frozen=True)
class LinearTerm:
    """One uncertain function split as ``f = Xi^T Y + nu`` (26), Appendix C.

    Attributes
    ----------
    name : str
        ``"f0"`` ... ``"f4"``.
    Y : casadi.SX
        Certain (regressor) vector, column.
    Xi : casadi.SX
        Uncertain parameter vector, column, same length.
    nu : casadi.SX
        Unknown remainder (scalar).
    f : casadi.SX
        The function written directly from (13)/(16) (``Xi^T Y + nu == f``).
    xi_names : tuple of str
        Names of the entries of ``Xi`` (``"Xi4"`` is ``1/beta_e``).
    """

    name: str
    Y: ca.SX
    Xi: ca.SX
    nu: ca.SX
    f: ca.SX
    xi_names: tuple[str, ...]


def control_functions(x1: Any, x2: Any, dP: Any, wdot: Any, p: Mapping[str, Any], lam1: float,
                      lam2: float) -> dict[str, ca.SX]:
    """``f0 ... f4`` of (13), (16), (17) written directly (not through the split).

    Parameters
    ----------
    x1, x2, dP, wdot : SX or float
        Position, velocity, ``P1 - P2`` and pump acceleration ``w'`` [rev/s^2].
    p : mapping
        Parameter values or symbols by name (see :data:`PARAMETER_SPECS`).
    lam1, lam2 : float
        Slopes of ``sm`` (7) and ``tanh`` (16).
    """
    A1, A2 = p["A1"], p["A2"]
    V1 = p["V10"] + A1 * x1
    V2 = p["V20"] - A2 * x1
    smp, smm = log_sigmoid(x2, lam1), log_sigmoid(-x2, lam1)
    f2 = (A1 * V2 * (-A1 * x2 - p["C_cli"] * dP + x2 * (A1 - A2) * smm)
          - A2 * V1 * (A2 * x2 + p["C_cli"] * dP + x2 * (A1 - A2) * smp)
          + (A1 * V2 + A2 * V1) * p["C_cpil"] * wdot)                                    # (13)
    return {
        "f0": ca.SX(p["M"]),                                                             # (17)
        "f1": -(p["b1"] * x1 + p["b23"] * x2 + p["b4"] * friction_tanh(x2, lam2)),       # (16)
        "f2": f2,
        "f3": p["D1"] * p["K_dr"] * (A2 * p["V10"] + A1 * p["V20"]),                      # (13), (47)
        "f4": V1 * V2 / p["beta_e"],                                                      # (13)
    }


def lip_terms(x1: Any, x2: Any, dP: Any, wdot: Any, p: Mapping[str, Any], lam1: float,
              lam2: float) -> dict[str, LinearTerm]:
    """The linear-in-parameter split of Appendix C, eqs. (44)-(48).

    Parameters
    ----------
    x1, x2, dP, wdot : SX or float
        Position, velocity, ``P1 - P2`` and pump acceleration (as in
        :func:`control_functions`).
    p : mapping
        Parameter values or symbols by name.
    lam1, lam2 : float
        Slopes of ``sm`` and ``tanh``.

    Notes
    -----
    The regressors ``Y3`` and
    ``Y4`` contain ``V10, V20`` (taken from ``p``; the observer passes its
    estimates).  Returns ``{"f0": LinearTerm, ..., "f4": LinearTerm}`` with
    ``Xi^T Y + nu == f`` exactly (see the module docstring for the corrected
    ``Y21, Y22, nu2``).
    """
    A1, A2 = p["A1"], p["A2"]
    fs = control_functions(x1, x2, dP, wdot, p, lam1, lam2)
    smp, smm = log_sigmoid(x2, lam1), log_sigmoid(-x2, lam1)
    S = p["V20"] * A1 + p["V10"] * A2
    out = {
        "f0": LinearTerm("f0", ca.SX(1.0), ca.SX(p["M"]), ca.SX(0.0), fs["f0"], ("M",)),           # (44)
        "f1": LinearTerm("f1", -ca.vertcat(x1, x2, friction_tanh(x2, lam2)),                        # (45)
                         ca.vertcat(p["b1"], p["b23"], p["b4"]), ca.SX(0.0), fs["f1"], ("b1", "b23", "b4")),
        "f2": LinearTerm("f2", ca.vertcat(-x2 * (A2**2 + A2 * (A1 - A2) * smp),                     # (46)
                                          -x2 * (A1**2 - A1 * (A1 - A2) * smm),
                                          -S * dP, S * wdot),
                         ca.vertcat(p["V10"], p["V20"], p["C_cli"], p["C_cpil"]),
                         A1 * A2 * (A1 - A2) * x1 * x2 * (1 - smp - smm), fs["f2"],
                         ("V10", "V20", "C_cli", "C_cpil")),
        "f3": LinearTerm("f3", ca.SX(p["K_dr"] * S), ca.SX(p["D1"]), ca.SX(0.0), fs["f3"], ("D1",)),  # (47)
        "f4": LinearTerm("f4", ca.SX((p["V10"] + A1 * x1) * (p["V20"] - A2 * x1)),                  # (48)
                         ca.SX(1.0 / p["beta_e"]), ca.SX(0.0), fs["f4"], ("Xi4",)),
    }
    return out


def chamber_rates(x: Any, v: Any, P1: Any, P2: Any, u: Any, ud: Any, p: Mapping[str, Any], lam1: float
                  ) -> tuple[ca.SX, ca.SX]:
    """``(P1', P2')`` of (2) with the flows (3)-(8), (11) under Assumption 1.

    Parameters
    ----------
    x, v, P1, P2 : SX or float
        Position, velocity and chamber pressures.
    u, ud : SX or float
        Input voltage and its rate (``w = K_dr u``, ``w' = K_dr ud``).
    p : mapping
        Parameter values or symbols by name.
    lam1 : float
        Slope of ``sm`` (7).
    """
    A1, A2 = p["A1"], p["A2"]
    w = p["K_dr"] * u                                                # (11)
    wd = p["K_dr"] * ud
    Qp = p["D1"] * w + p["C_cpil"] * wd                              # (4), (8), lumps of (47)
    Q1d = -v * (A1 - A2) * log_sigmoid(-v, lam1)                     # (6)
    Q5c = v * (A1 - A2) * log_sigmoid(v, lam1)                       # (6)
    Q1 = Qp - Q1d                                                    # (3), Q1r = 0
    Q2 = -Qp + Q5c                                                   # (3), Q2 = Q2p + Q5c, Q2r = 0
    Qcli = p["C_cli"] * (P1 - P2)                                    # (8)
    P1d = p["beta_e"] / (p["V10"] + A1 * x) * (Q1 - A1 * v - Qcli)    # (2)
    P2d = p["beta_e"] / (p["V20"] - A2 * x) * (Q2 + A2 * v + Qcli)    # (2)
    return P1d, P2d


def build(form: str = "physical", *, lam1: float = 1000.0, lam2: float = 2.0, input_rate: bool = True,
          load: ReferenceSpec | None = None, **opts: Any) -> Model:
    """Build the EHS model of paper 004.

    Parameters
    ----------
    form : {"physical", "control"}
        ``physical``: states ``x, v, P1, P2``; ``control``: states
        ``x1, x2, x3, dP`` (see the module docstring).
    lam1, lam2 : float
        Slopes [s/m] of ``sm`` (7) and of the friction ``tanh`` (16).
    input_rate : bool
        Whether the pump flow reads ``w' = K_dr u'`` (the ``C_cpil`` term).
    load : ReferenceSpec, optional
        Extra external force ``F_d(t)`` [N] added to ``F_ext`` (14).

    Returns
    -------
    Model
        Nominal parameters are the identified values of Section 4.

    Raises
    ------
    ModelError
        Unknown form or option.
    """
    if opts:
        raise ModelError(f"ehs_pump: unknown options {sorted(opts)}")
    if form not in ("physical", "control"):
        raise ModelError(f"ehs_pump: form must be 'physical' or 'control', got {form!r}")
    if not (lam1 > 0 and lam2 > 0):
        raise ModelError("ehs_pump: lam1 and lam2 must be positive")
    desc = __doc__ or ""
    b = ModelBuilder("ehs_pump" if form == "physical" else "ehs_pump_control", desc)
    half = TABLE2["d_f"] / 2
    if form == "physical":
        x = b.state("x1", unit="m", description="cylinder position x, zero mid-stroke (9)", limit=half)
        v = b.state("x2", unit="m/s", description="cylinder velocity")
        P1 = b.state("p1", unit="Pa", description="chamber-1 gauge pressure P1 (2)")
        P2 = b.state("p2", unit="Pa", description="chamber-2 gauge pressure P2 (2)")
    else:
        x = b.state("x1", unit="m", description="position (12)", limit=half)
        v = b.state("x2", unit="m/s", description="velocity (12)")
        x3 = b.state("x3", unit="N", description="A1 P1 - A2 P2 (12)")
        dP = b.state("dP", unit="Pa", description="P1 - P2 (completes (12); f2 reads it)")
    u = b.input("u", unit="V", description="driver input voltage, w = K_dr u (11)")
    ud = b.input_rate("u") if input_rate else ca.SX(0.0)
    p = declare_parameters(b)
    Fd = reference_expression(load, b.t) if load is not None else ca.SX(0.0)
    if form == "physical":
        Fsum = p["b1"] * x + p["b23"] * v + p["b4"] * friction_tanh(v, lam2) + Fd      # (14)-(16)
        P1d, P2d = chamber_rates(x, v, P1, P2, u, ud, p, lam1)
        b.ode("x1", v)
        b.ode("x2", (p["A1"] * P1 - p["A2"] * P2 - Fsum) / p["M"])                       # (1)
        b.ode("p1", P1d)
        b.ode("p2", P2d)
        b.signal("x3", p["A1"] * P1 - p["A2"] * P2)
        b.signal("F_load", Fsum)
    else:
        A1, A2 = p["A1"], p["A2"]
        fs = control_functions(x, v, dP, p["K_dr"] * ud, p, lam1, lam2)
        b.ode("x1", v)                                                                     # (12)
        b.ode("x2", (x3 + fs["f1"] - Fd) / fs["f0"])                                       # (17)
        b.ode("x3", (fs["f2"] + fs["f3"] * u) / fs["f4"])                                  # (12), (17)
        P1 = (x3 - A2 * dP) / (A1 - A2)
        P2 = (x3 - A1 * dP) / (A1 - A2)
        P1d, P2d = chamber_rates(x, v, P1, P2, u, ud, p, lam1)
        b.ode("dP", P1d - P2d)
        b.signal("F_load", -fs["f1"] + Fd)
    # a log starts inside the stroke (9); the gauge pressures cannot be below vacuum (-1 atm)
    b.initial_bounds("x1", -half, half)
    if form == "physical":
        b.initial_bounds("p1", -1.01325e5, math.inf)
        b.initial_bounds("p2", -1.01325e5, math.inf)
    # the same measured outputs in both forms (the log columns of Section 4)
    for nm, e, un in (("x", x, "m"), ("v", v, "m/s"), ("P1", P1, "Pa"), ("P2", P2, "Pa")):
        b.output(nm, e, unit=un, description="measured (Section 4: encoder, pressure transducers)")
    return b.build()


def linear_split(model: Model, lam1: float = 1000.0, lam2: float = 2.0) -> dict[str, LinearTerm]:
    """Appendix C split (:func:`lip_terms`) in the symbols of a built EHS ``model``.

    For the physical form ``x1 = x, x2 = v, dP = P1 - P2``; for the control
    form the states themselves.  ``w' = K_dr u'`` uses the model's input-rate
    symbol.  ``lam1, lam2`` must match those the model was built with.
    """
    p = {n: model.param(n) for n in model.parameters.names}
    names = model.state_names
    if names == ["x1", "x2", "p1", "p2"]:
        x1, x2, dP = model.state("x1"), model.state("x2"), model.state("p1") - model.state("p2")
    elif names == ["x1", "x2", "x3", "dP"]:
        x1, x2, dP = model.state("x1"), model.state("x2"), model.state("dP")
    else:
        raise ModelError(f"linear_split: {model.name} is not an EHS model")
    return lip_terms(x1, x2, dP, p["K_dr"] * model.ud[0], p, lam1, lam2)
