"""Assemble a plant, a controller and a scenario into one closed-loop vector field.

The closed-loop state is ``z = [x; xc]`` (plant states, then controller
states).  Everything the fixed-step integrator needs is expressed here once,
symbolically:

* the reference symbols of the controller are replaced by the scenario's
  reference expressions of time (derivatives by automatic differentiation);
* plant inputs are replaced by the control laws (or, for an input declared
  with a delay, by the law evaluated ``tau`` seconds earlier, zero before
  ``t = 0``: the actuator is idle before the run starts);
* the input rates ``ud`` of rate-driven plants (Bouc-Wen driven by the
  input) are the exact time derivatives of the control laws along the
  closed-loop field: ``dk/dt = dk/dt|_explicit + dk/dz . zdot + sum_j dk/dd_j . dd_j/dt``,
  where the rate of a delayed argument is read from the history together with
  its value.  A law that depends on a rate-driven state would make this an
  algebraic loop; that is rejected.

Delayed arguments (plant and controller) are collected in one list; for each
the simulator keeps a history of the delayed expression and its rate on the
time grid.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from idkit.errors import ModelError
from idkit.model import Delay
from idkit.references import reference_derivatives
from idkit.scenario import Run

__all__ = ["ClosedLoopSystem", "assemble"]


@dataclass(frozen=True)
class ClosedLoopSystem:
    """Symbolic closed loop ready for integration.

    Attributes
    ----------
    t : casadi.SX
        Time symbol.
    z : casadi.SX
        Closed-loop state ``[x; xc]``.
    P : casadi.SX
        Numeric parameters ``[plant p; controller gains]``.
    delays : tuple of Delay
        All delayed arguments; ``expr`` is an expression of ``t, z, P``.
    dval, drate : casadi.SX
        Symbols for the delayed values and their time derivatives
        (``d/dt [expr(t - tau(t))]``, already multiplied by ``1 - tau'``).
    zdot : casadi.SX
        ``dz/dt`` as an expression of ``t, z, P, dval, drate``.
    u : casadi.SX
        Controller commands (plant input order) as expressions of
        ``t, z, P, dval``.
    u_applied : casadi.SX
        Inputs the plant actually receives (differs for delayed inputs).
    outputs : casadi.SX
        Plant outputs ``y = h(t, x, u_applied, p)``.
    signals : dict
        Recorded signals (errors, controller and plant signals, references).
    errors : tuple of str
        Names of the tracking errors in ``signals``.
    state_names, input_names, output_names : list of str
        Names in vector order.
    limits : dict
        ``signal name -> limit`` for constraints to monitor.
    invariants : tuple of (str, casadi.SX)
        ``(name, |expr| - bound)`` of the plant's invariants: positive means the
        integration broke a bound the exact solution satisfies.
    """

    t: ca.SX
    z: ca.SX
    P: ca.SX
    delays: tuple[Delay, ...]
    dval: ca.SX
    drate: ca.SX
    zdot: ca.SX
    u: ca.SX
    u_applied: ca.SX
    outputs: ca.SX
    signals: dict[str, ca.SX]
    errors: tuple[str, ...]
    state_names: list[str]
    input_names: list[str]
    limits: dict[str, float]
    output_names: tuple[str, ...] = ()
    invariants: tuple[tuple[str, ca.SX], ...] = ()


def _delay_rate_factor(d: Delay, t: ca.SX) -> ca.SX:
    if d.constant:
        return ca.SX(1.0)
    return 1 - ca.jacobian(d.tau, t)


def assemble(run: Run) -> ClosedLoopSystem:
    """Build the :class:`ClosedLoopSystem` of a :class:`~idkit.scenario.Run`."""
    m, c = run.plant, run.controller
    if c.plant is not m and c.plant.name != m.name:
        raise ModelError(f"run {run.label}: controller {c.name} was written for plant {c.plant.name}, not {m.name}")
    t = m.t
    z = ca.vertcat(m.x, c.xc)
    P = ca.vertcat(m.p, c.g)

    # references -> expressions of t
    rexpr = []
    for name, order in c.reference_names:
        if name not in run.references:
            raise ModelError(f"run {run.label}: no reference given for {name!r}")
        rexpr += reference_derivatives(run.references[name], t, order)
    unknown = set(run.references) - {n for n, _ in c.reference_names}
    if unknown:
        raise ModelError(f"run {run.label}: controller {c.name} has no reference {sorted(unknown)}")
    # densify: derivatives of constants are structural zeros, the symbols are dense
    r_val = ca.densify(ca.vertcat(*rexpr)) if rexpr else ca.SX(0, 1)

    def bind(e: ca.SX) -> ca.SX:
        return ca.substitute(ca.SX(e), c.r, r_val) if c.r.numel() else ca.SX(e)

    law = bind(c.law)
    ctrl_rhs = bind(c.rhs)

    delays: list[Delay] = list(m.delays) + [
        Delay(d.name, d.symbol, bind(d.expr), d.tau, d.tau_min, d.tau_max) for d in c.delays
    ]

    # input delays: the plant receives law(t - tau), zero before t = 0
    u_applied = [law[i] for i in range(m.nu)]
    for i, name in enumerate(m.input_names):
        if name in m.input_delays:
            if c.d.numel():
                raise ModelError(f"run {run.label}: a delayed input with a controller that reads delayed "
                                 "signals is not supported")
            tau = m.input_delays[name]
            sym = ca.SX.sym(f"{name}_input_delayed")
            delays.append(Delay(f"{name}_input_delayed", sym, law[i], tau, tau, tau))
            u_applied[i] = ca.if_else(t >= tau, sym, 0.0)
    u_app = ca.vertcat(*u_applied) if u_applied else ca.SX(0, 1)

    nd = len(delays)
    dsym = ca.vertcat(*[d.symbol for d in delays]) if nd else ca.SX(0, 1)
    dval = ca.SX.sym("dval", nd)
    drate = ca.SX.sym("drate", nd)

    def with_delays(e: ca.SX) -> ca.SX:
        return ca.substitute(e, dsym, dval) if nd else e

    delays_out = tuple(
        Delay(d.name, dval[j], d.expr, d.tau, d.tau_min, d.tau_max) for j, d in enumerate(delays)
    )
    u_app = with_delays(u_app)
    law_d = with_delays(law)

    # plant rhs with u := applied input, ud := placeholder first
    ud_sym = ca.SX.sym("ud_cl", m.nu)
    plant_rhs = ca.substitute(m.rhs, ca.vertcat(m.u, m.ud, m.d), ca.vertcat(u_app, ud_sym, (dsym[: len(m.delays)] if m.delays else ca.SX(0, 1))))
    plant_rhs = with_delays(plant_rhs)
    ctrl_rhs = with_delays(ca.substitute(ctrl_rhs, m.u, law) if ca.depends_on(ctrl_rhs, m.u) else ctrl_rhs)
    zdot0 = ca.vertcat(plant_rhs, ctrl_rhs)

    if m.uses_input_rate:
        if m.input_delays:
            raise ModelError(f"run {run.label}: input rates of delayed inputs are not supported")
        # states whose derivative depends on ud must not appear in the law
        rate_states = [i for i in range(m.nx) if ca.depends_on(zdot0[i], ud_sym)]
        for i in rate_states:
            if ca.depends_on(law_d, z[i]):
                raise ModelError(f"run {run.label}: the control law depends on {m.state_names[i]}, whose rate "
                                 "depends on the input rate (algebraic loop)")
        zdot_noud = ca.substitute(zdot0, ud_sym, ca.SX.zeros(m.nu))
        ud_expr = ca.jacobian(law_d, t) + ca.mtimes(ca.jacobian(law_d, z), zdot_noud)
        if nd:
            ud_expr = ud_expr + ca.mtimes(ca.jacobian(law_d, dval), drate)
        zdot = ca.substitute(zdot0, ud_sym, ud_expr)
        ud_final = ud_expr
    else:
        zdot = ca.substitute(zdot0, ud_sym, ca.SX.zeros(m.nu))
        ud_final = ca.SX.zeros(m.nu)

    # recorded signals
    sig: dict[str, ca.SX] = {}
    for i, name in enumerate(m.input_names):
        if name in m.input_delays:
            sig[f"{name}_command"] = law_d[i]
    idx = 0
    for name, order in c.reference_names:
        sig[name] = r_val[idx]
        idx += order + 1
    subs_from = ca.vertcat(m.u, m.ud, m.d)
    subs_to = ca.vertcat(u_app, ud_final, (dsym[: len(m.delays)] if m.delays else ca.SX(0, 1)))
    for name, e in m.signals.items():
        sig[name] = with_delays(ca.substitute(e, subs_from, subs_to))
    for name, e in c.signals.items():
        e2 = ca.substitute(bind(e), m.u, u_app) if ca.depends_on(ca.SX(e), m.u) else bind(e)
        sig[name] = with_delays(e2)
    for name, e in run.errors.items():
        sig[name] = with_delays(bind(e))

    limits: dict[str, float] = {}
    for s in m.states:
        if s.limit is not None:
            limits[s.name] = float(s.limit)
    for s in m.inputs:
        if s.limit is not None:
            limits[s.name] = float(s.limit)
    for cons in run.constraints:
        limits[cons.signal] = float(cons.limit)

    names_z = m.state_names + c.state_names
    for sname in limits:
        if sname not in sig and sname not in names_z and sname not in m.input_names:
            raise ModelError(f"run {run.label}: constraint on unknown signal {sname!r}")

    return ClosedLoopSystem(
        t=t, z=z, P=P, delays=delays_out, dval=dval, drate=drate, zdot=zdot, u=law_d, u_applied=u_app,
        outputs=with_delays(ca.substitute(m.y, m.u, u_app)) if m.ny else ca.SX(0, 1), signals=sig, errors=tuple(run.errors), state_names=names_z, input_names=m.input_names, limits=limits,
        output_names=tuple(m.output_names),
        invariants=tuple((n, ca.fabs(e) - b) for n, (e, b) in m.invariants.items()),
    )
