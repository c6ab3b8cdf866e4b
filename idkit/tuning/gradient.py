"""Gradient-based search of the gains: exact sensitivities of the simulated cost, SLSQP with the constraints.

The closed loop's own RK4 step (:func:`idkit.simulation.integrator.build_step`, the step the
simulator runs) is chained over the horizon with ``mapaccum`` and differentiated by CasADi's
algorithmic differentiation with respect to the free gains: the forward sensitivities of the
final carry give the exact gradient of the *discrete* simulated cost (sums of squares, control
energy) and of the monitored maxima (the design constraints, through ``fmax``), mapped over the
parameter samples.  SLSQP (scipy) minimises the cost in the unit box with

* the design constraints ``1 - max|s| / limit >= 0`` at every sample (exact gradients);
* the scenario's condition margins ``>= safety`` (rebuilt per point through the design, as in
  :mod:`idkit.tuning.evaluate`; their gradients by forward differences of those rebuilt margins).

Every accepted iterate is re-measured by :class:`~idkit.tuning.evaluate.Evaluator` (the compiled
simulator), so the record, the incumbent and the reported numbers never come from the
sensitivity code.  The method needs a smooth loop: no delays (the chained step carries no delay
history), no ``peak``/``iae``/``itae`` terms and no ``worst``/``cvar`` risk over several samples
(:func:`gradient_obstacles`).
"""
from __future__ import annotations

import math
import time
from typing import Any, Callable

import casadi as ca
import numpy as np

from idkit.tuning.search import SearchRecord, from_unit, to_unit

__all__ = ["gradient_obstacles", "Sensitivity", "run_gradient"]


def gradient_obstacles(prep: Any) -> list[str]:
    """Why the gradient method cannot run on this loop (empty: it can).

    Parameters
    ----------
    prep : Prepared
        The design being tuned (:func:`idkit.tuning.prepare.prepare`).
    """
    out = []
    run = prep.run
    if run.plant.delays or run.controller.delays or run.plant.input_delays:
        out.append("the loop has delays")
    kinds = sorted({t.kind for t in prep.spec.terms} & {"peak", "iae", "itae"})
    if kinds:
        out.append(f"the objective has {', '.join(kinds)} terms (not differentiable everywhere)")
    if prep.samples.n > 1 and prep.spec.risk != "mean":
        out.append(f"the risk measure {prep.spec.risk} over several samples is a maximum")
    return out


class Sensitivity:
    """Simulated objective terms and constraint maxima, and their exact gradients in the free gains.

    Parameters
    ----------
    run : Run
        The augmented run of the evaluator (the same closed loop the simulator runs).
    spec : TuneSpec
        Free gains and objective terms (``ise`` and ``effort`` only).
    samples : ParameterSamples
        Plant-parameter samples.
    """

    def __init__(self, run: Any, spec: Any, samples: Any) -> None:
        from idkit.simulation.closedloop import assemble
        from idkit.simulation.integrator import build_step
        from idkit.simulation.runner import check_run, initial_state, parameter_vector

        self.spec, self.samples = spec, samples
        cl = assemble(run)
        step, lay = build_step(cl, run.dt, 0.0, record=False)
        n = check_run(run)
        self.n_steps, self.dt = n, float(run.dt)
        pnames = list(run.plant.parameters.names) + list(run.controller.gains.names)
        self.base = parameter_vector(run)
        self.pidx = {k: pnames.index(k) for k in samples.values}
        self.gidx = [pnames.index(g) for g in spec.names]
        C0 = np.zeros(lay.n_carry)
        C0[1:1 + lay.nz] = initial_state(run)
        C0[lay.metric_slices["transient"][0]] = float(run.transient)
        sl = lay.metric_slices
        rows = []
        for t in spec.terms:
            if t.kind == "ise":
                rows.append(sl["sse"][0] + list(lay.error_names).index(t.signal))
            else:
                rows.append(sl["energy"][0] + list(cl.input_names).index(t.signal))
        self.scale = np.array([self.dt if t.kind == "ise" else 1.0 for t in spec.terms])
        self.weights = np.array([t.weight for t in spec.terms])
        self.limits = [(n_, float(cl.limits[n_])) for n_ in lay.limit_names if math.isfinite(float(cl.limits[n_]))]
        lim_rows = [sl["limmax"][0] + list(lay.limit_names).index(n_) for n_, _ in self.limits]
        pick = rows + lim_rows + [sl["nonfinite"][0]]
        self.fun, self.compile_info = _sensitivity_function(step, lay.n_carry, len(self.base), self.gidx, n, C0, pick,
                                                            samples.n)
        self.n_terms = len(rows)

    def evaluate(self, gains: np.ndarray) -> dict[str, Any]:
        """Mean objective, its gradient, constraint margins (per sample) and their gradients, in the gains.

        Parameters
        ----------
        gains : ndarray
            Values of the free gains (in the order of ``spec.gains``).
        """
        S = self.samples.n
        Pm = np.tile(self.base[:, None], (1, S))
        for k, i in self.pidx.items():
            Pm[i, :] = np.asarray(self.samples.values[k], float)
        for j, i in enumerate(self.gidx):
            Pm[i, :] = float(gains[j])
        y, J = self.fun(Pm)
        y = np.array(y, float).reshape(-1, S)
        d = len(self.gidx)
        Jm = np.array(J, float)  # the mapped sensitivities side by side: (ny, d * S)
        J = np.stack([Jm[:, s * d:(s + 1) * d] for s in range(S)], axis=2)
        nt = self.n_terms
        terms = y[:nt] * self.scale[:, None]
        dterms = J[:nt] * self.scale[:, None, None]
        obj = float(np.mean(self.weights @ terms))
        dobj = np.mean(np.einsum("t,tgs->gs", self.weights, dterms), axis=1)
        lim = np.array([v for _, v in self.limits])[:, None] if self.limits else np.zeros((0, 1))
        margins = 1.0 - y[nt:nt + len(self.limits)] / lim
        dmargins = -J[nt:nt + len(self.limits)] / lim[:, :, None]
        finite = bool(np.all(y[-1] == 0) and np.all(np.isfinite(y)) and np.all(np.isfinite(J)))
        return {"objective": obj, "gradient": dobj, "margins": margins.reshape(-1),
                "margin_jacobian": np.transpose(dmargins, (0, 2, 1)).reshape(-1, len(self.gidx)), "finite": finite}


def _sensitivity_function(step: ca.Function, nc: int, nP: int, gidx: list[int], n: int, C0: np.ndarray,
                          pick: list[int], ns: int) -> tuple[ca.Function, dict[str, Any]]:
    """``P (nP x ns) -> (carry entries, their sensitivities to P[gidx])`` after ``n`` steps, per sample.

    Forward sensitivities: the step is extended by ``S' = (d step / d carry) S + d step / d gains`` (SX
    Jacobians of the simulator's own step) and the extended step is chained with ``mapaccum``; compiled
    with the C compiler when there is one (:func:`idkit.simulation.compile.compiled`).
    """
    from idkit.simulation.compile import compiled

    d = len(gidx)
    c = ca.SX.sym("c", nc)
    Sc = ca.SX.sym("S", nc, d)
    P = ca.SX.sym("P", nP)
    cn = step(c, ca.SX(0, 1), P)[0]
    g = ca.vertcat(*[P[i] for i in gidx])
    Sn = ca.mtimes(ca.jacobian(cn, c), Sc) + ca.jacobian(cn, g)
    aug = ca.Function("tune_fwd_step", [ca.vertcat(c, ca.vec(Sc)), P], [ca.vertcat(cn, ca.vec(Sn))])
    acc = aug.mapaccum("tune_fwd", n)
    Pm = ca.MX.sym("P", nP)
    x0 = ca.DM(np.concatenate([C0, np.zeros(nc * d)]))
    xN = acc(x0, Pm)[:, -1]
    Sfin = ca.reshape(xN[nc:], nc, d)
    f = ca.Function("tune_sens", [Pm], [xN[pick], Sfin[pick, :]])
    return compiled(f.map(ns, "serial"))


def _condition_values(evaluator: Any, gains: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Condition margins minus what each must keep, at the nominal parameters (rebuilt through the design)."""
    conds, errors, loose = evaluator._conditions(np.atleast_2d(gains))
    names = sorted(conds)
    if errors[0]:
        return np.full(max(1, len(names)), -1e3), names
    req = [0.0 if k in loose else evaluator.spec.safety for k in names]
    return np.array([float(conds[k][0]) - r for k, r in zip(names, req)]), names


def run_gradient(evaluator: Any, spec: Any, start: np.ndarray, *, budget: float,
                 progress: Callable[[SearchRecord], None] | None = None
                 ) -> tuple[SearchRecord, str, dict[str, Any]]:
    """SLSQP on the exact sensitivities from ``start`` (see the module docstring).

    Parameters
    ----------
    evaluator : Evaluator
        Measures candidates with the compiled simulator (its augmented run is differentiated).
    spec : TuneSpec
        Free gains, bounds, safety margin, ``max_evaluations``.
    start : ndarray
        Starting gains.
    budget : float
        Wall-clock seconds.
    progress : callable, optional
        Called with the record after every iterate.

    Returns
    -------
    (SearchRecord, str, dict)
        The record (every iterate re-measured by the compiled simulator), the status
        (``converged``, ``max_evaluations``, ``budget``, ``stalled``) and SLSQP's own report.
    """
    from scipy.optimize import minimize

    free = spec.gains
    sens = Sensitivity(evaluator.aug, spec, evaluator.samples)
    rec = SearchRecord()
    rec.add(evaluator.evaluate(np.atleast_2d(start)), evaluator.simulations)
    u0 = np.clip(to_unit(np.asarray(start, float), free), 0.0, 1.0)
    cache: dict[bytes, dict[str, Any]] = {}

    def chain(u: np.ndarray) -> np.ndarray:  # dg/du of from_unit, per coordinate
        g = from_unit(u[None, :], free)[0]
        span = np.array([(math.log(f.upper) - math.log(f.lower)) * g[j] if f.scale == "log" else f.upper - f.lower
                         for j, f in enumerate(free)])
        return span

    def at(u: np.ndarray) -> dict[str, Any]:
        key = np.asarray(u, float).tobytes()
        if key not in cache:
            g = from_unit(u[None, :], free)[0]
            out = sens.evaluate(g)
            evaluator.simulations += evaluator.samples.n
            c, _ = _condition_values(evaluator, g)
            h = 1e-6
            dc = np.stack([(_condition_values(evaluator, from_unit((u + h * e)[None, :], free)[0])[0] - c) / h
                           for e in np.eye(len(u))], axis=1)
            out.update({"g": g, "cond": c, "dcond": dc, "chain": chain(u)})
            cache[key] = out
        return cache[key]

    def f(u: np.ndarray) -> float:
        v = at(u)
        return v["objective"] if v["finite"] else 1e30

    def df(u: np.ndarray) -> np.ndarray:
        v = at(u)
        return v["gradient"] * v["chain"]

    def cons(u: np.ndarray) -> np.ndarray:
        v = at(u)
        return np.concatenate([v["margins"], v["cond"]])

    def dcons(u: np.ndarray) -> np.ndarray:
        v = at(u)
        return np.vstack([v["margin_jacobian"] * v["chain"][None, :], v["dcond"]])

    state = {"status": "converged"}
    t0 = time.perf_counter()

    def callback(u: np.ndarray) -> None:
        rec.add(evaluator.evaluate(from_unit(u[None, :], free)), evaluator.simulations)
        if progress:
            progress(rec)
        if time.perf_counter() - t0 >= budget:
            state["status"] = "budget"
            raise StopIteration
        if rec.evaluations >= spec.max_evaluations:
            state["status"] = "max_evaluations"
            raise StopIteration

    info: dict[str, Any] = {}
    try:
        r = minimize(f, u0, jac=df, method="SLSQP", bounds=[(0.0, 1.0)] * len(u0),
                     constraints=[{"type": "ineq", "fun": cons, "jac": dcons}], callback=callback,
                     options={"maxiter": 200, "ftol": 1e-12})
        info = {"message": str(r.message), "nit": int(r.nit), "success_flag_not_trusted": bool(r.success)}
        rec.add(evaluator.evaluate(from_unit(np.asarray(r.x)[None, :], free)), evaluator.simulations)
        if not r.success and state["status"] == "converged":
            state["status"] = "stalled"
    except StopIteration:
        info = {"message": f"stopped: {state['status']}"}
    info["sensitivity_evaluations"] = len(cache)
    return rec, state["status"], info
