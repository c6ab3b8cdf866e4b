"""Objective, design constraints and condition margins of candidate gains, many at a time.

Every candidate gain vector is simulated at every parameter sample in one call of the
compiled closed loop (:func:`idkit.simulation.runner.simulate_samples`, columns
``candidate * S + sample``).  The objective terms are read from the simulator's metrics of
an *augmented* run: the design's run with extra recorded errors and monitored signals
(``sqrt|e|`` gives ``sum |e|`` through the sum of squares, ``sqrt(t |e|)`` gives ``sum t |e|``,
a monitored ``|u|`` with an infinite limit gives ``max |u|``), so no dynamics is restated.

Constraints are of two kinds:

* the design's constraints and the plant's state/input limits: margin ``1 - max|s| / limit``
  at every sample (a diverged sample has margin ``-inf``);
* the scenario's proved conditions: for each candidate the design is rebuilt with the
  candidate's gains and the scenario's own ``certification(design)`` is evaluated in floats
  (:data:`idkit.certification.conditions.FLOAT`), as ``idkit certify`` would at that point;
  each Lyapunov/Riccati equation of the problem contributes ``-max Re eig`` of its closed-loop
  matrix.  Each must exceed ``safety`` while searching; the interval proof decides at the end.

The best candidate of every batch is simulated again at ``dt / 2`` and refused when its figures
move by more than :data:`TOL_HALF_STEP` (so the search cannot exploit integration error).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from fractions import Fraction
from typing import Any, Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from idkit.errors import IdkitError
from idkit.scenario import Constraint, Run
from idkit.tuning.samples import ParameterSamples, risk
from idkit.tuning.spec import Term, TuneSpec

__all__ = ["Evaluation", "Evaluator", "augment_run", "condition_margins", "non_strict", "step_disagreement",
           "INFEASIBLE", "TOL_HALF_STEP"]

#: Penalised objective of an infeasible candidate: ``INFEASIBLE * (1 + violation)`` (above any feasible value).
INFEASIBLE = 1e12
#: Largest relative change of a term or a constrained maximum from ``dt`` to ``dt / 2`` for a reliable integration.
TOL_HALF_STEP = 1e-2


def step_disagreement(a: "Evaluation", i: int, b: "Evaluation", j: int) -> float:
    """Largest relative difference of the terms and constrained maxima of candidate ``i`` of ``a`` and ``j`` of ``b``.

    Parameters
    ----------
    a, b : Evaluation
        The same candidate evaluated at two steps.
    i, j : int
        Its index in each.
    """
    worst = 0.0
    pairs = [(a.terms[k][i], b.terms[k][j]) for k in a.terms]
    pairs += [(1.0 - a.constraints[k][i], 1.0 - b.constraints[k][j]) for k in a.constraints]
    for x, y in pairs:
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            return math.inf
        worst = max(worst, float(np.max(np.abs(x - y) / np.maximum(np.maximum(np.abs(x), np.abs(y)), 1e-300))))
    return worst


def augment_run(run: Run, terms: Sequence[Term]) -> tuple[Run, set[str]]:
    """The run with the errors and monitored signals the objective terms read; and the names added as limits.

    Parameters
    ----------
    run : Run
        The design's run.
    terms : sequence of Term
        The objective terms.
    """
    errors = dict(run.errors)
    t = run.plant.t
    for term in terms:
        if term.kind in ("iae", "itae"):
            e = ca.fabs(ca.SX(run.errors[term.signal]))
            errors[f"__{term.kind}_{term.signal}"] = ca.sqrt(e) if term.kind == "iae" else ca.sqrt(t * e)
    limited = {s.name for s in run.plant.states if s.limit is not None}
    limited |= {s.name for s in run.plant.inputs if s.limit is not None} | {c.signal for c in run.constraints}
    added = {term.signal for term in terms if term.kind == "peak" and term.signal not in limited}
    extra = tuple(Constraint(f"__peak_{s}", s, math.inf) for s in sorted(added))
    return replace(run, errors=errors, constraints=tuple(run.constraints) + extra), added


def _float(v: Any) -> float:
    return float(Fraction(v)) if isinstance(v, str) else float(v)


def condition_margins(problem: Any) -> dict[str, float]:
    """Float margins of a certification problem's conditions and equations (positive: holds).

    Non-strict conditions (``>= 0``) are listed by :func:`non_strict`; they need no safety margin.

    Parameters
    ----------
    problem : CertificationProblem
        A scenario's problem at one design point.
    """
    from idkit.certification.conditions import FLOAT

    point = {k: _float(v) for k, v in problem.point.items()}
    out: dict[str, float] = {}
    for c in problem.conditions:
        try:
            out[c.id] = float(c.margin(point, FLOAT))
        except (ArithmeticError, ValueError):
            out[c.id] = -math.inf
    for rp in problem.riccati:
        A = np.atleast_2d(np.asarray(rp.A, float))
        if rp.closed_loop_B is not None and rp.closed_loop_K is not None and np.any(rp.closed_loop_K):
            B = np.asarray(rp.closed_loop_B, float).reshape(A.shape[0], -1)
            A = A - B @ np.asarray(rp.closed_loop_K, float).reshape(A.shape[0], -1).T
        elif np.any(np.asarray(rp.M, float)):
            continue  # a Riccati equation with quadratic term and no gain: decided by the certificate only
        ev = np.linalg.eigvals(A) if np.all(np.isfinite(A)) else np.array([math.inf])
        out[f"hurwitz.{rp.equation}"] = float(-np.max(ev.real))
    return {k: (v if math.isfinite(v) else -math.inf) for k, v in out.items()}


def non_strict(problem: Any) -> set[str]:
    """Ids of the problem's conditions that hold at margin 0 (``strict = False``).

    Parameters
    ----------
    problem : CertificationProblem
        A scenario's problem.
    """
    return {c.id for c in problem.conditions if not c.strict}


@dataclass
class Evaluation:
    """Everything measured at a batch of candidates (``n`` candidates, ``S`` samples).

    Attributes
    ----------
    gains : ndarray, shape (n, d)
        The candidates.
    objective : ndarray, shape (n,)
        Risk measure of the weighted objective over the samples.
    per_sample : ndarray, shape (n, S)
        Weighted objective at each sample.
    terms : dict
        Term label -> (n, S) unweighted values.
    constraints : dict
        Constraint name -> (n, S) margins ``1 - max|s| / limit``.
    conditions : dict
        Condition id -> (n,) float margins at the nominal parameters.
    errors : list of str or None
        Why a candidate could not be built (None: it was).
    """

    gains: np.ndarray
    objective: np.ndarray
    per_sample: np.ndarray
    terms: dict[str, np.ndarray]
    constraints: dict[str, np.ndarray]
    conditions: dict[str, np.ndarray]
    errors: list[str | None] = field(default_factory=list)
    safety: float = 0.0
    non_strict: set[str] = field(default_factory=set)
    step_check: dict[int, float] = field(default_factory=dict)
    step_checked: bool = False

    def required(self, cid: str) -> float:
        """Smallest margin condition ``cid`` must keep while searching (0 for a non-strict one).

        Parameters
        ----------
        cid : str
            Condition id.
        """
        return 0.0 if cid in self.non_strict else self.safety

    def violation(self) -> np.ndarray:
        """Sum of the constraint and condition shortfalls per candidate (0: feasible)."""
        v = np.zeros(len(self.gains))
        for m in self.constraints.values():
            v += np.sum(np.clip(-np.where(np.isfinite(m), m, -1e3), 0, None), axis=1)
        for k, m in self.conditions.items():
            v += np.clip(self.required(k) - np.where(np.isfinite(m), m, -1e3), 0, None)
        v += np.array([1e3 if e else 0.0 for e in self.errors] or [0.0] * len(self.gains))
        return v

    def feasible(self) -> np.ndarray:
        """Candidates meeting every constraint at every sample and every condition with the safety margin."""
        return (self.violation() == 0) & np.isfinite(self.objective)

    def penalised(self) -> np.ndarray:
        """The objective for the optimiser: feasible ones as they are, the others above all of them."""
        v = self.violation()
        ok = (v == 0) & np.isfinite(self.objective)
        return np.where(ok, self.objective, INFEASIBLE * (1.0 + v))

    def binding(self, i: int) -> tuple[str, float]:
        """The constraint or condition with the smallest margin at candidate ``i`` (name, margin).

        Parameters
        ----------
        i : int
            Candidate index.
        """
        items = [(f"constraint {k}", float(np.min(np.where(np.isfinite(m[i]), m[i], -math.inf))))
                 for k, m in self.constraints.items()]
        items += [(f"condition {k}", float(m[i]) - self.required(k)) for k, m in self.conditions.items()]
        if self.errors and self.errors[i]:
            items.append((f"design {self.errors[i]}", -math.inf))
        return min(items, key=lambda kv: kv[1]) if items else ("none", math.inf)


class Evaluator:
    """Evaluate candidate gains of one design over parameter samples.

    Parameters
    ----------
    run : Run
        The design's run at the nominal (identified) parameters.
    spec : TuneSpec
        The validated ``[tune]`` table.
    samples : ParameterSamples
        Plant-parameter samples.
    problem_of : callable
        ``gains -> CertificationProblem`` of the design rebuilt with those gains (None: no conditions).
    threads : int
        Threads of the compiled simulator.
    check_step : bool
        Re-simulate the best candidate of every batch at ``dt / 2``: when a term or a constrained
        maximum moves by more than :data:`TOL_HALF_STEP`, the candidate is refused (an integration
        artefact must not look like good gains).
    """

    def __init__(self, run: Run, spec: TuneSpec, samples: ParameterSamples,
                 problem_of: Callable[[Mapping[str, float]], Any] | None, threads: int = 2,
                 check_step: bool = True) -> None:
        self.run = run
        self.spec = spec
        self.samples = samples
        self.problem_of = problem_of
        self.threads = threads
        self.check_step = check_step
        self.aug, self.added = augment_run(run, spec.terms)
        self.simulations = 0
        self._half: Evaluator | None = None

    def _check_best(self, ev: Evaluation) -> None:
        """The half-step check of the batch's best candidate (see ``check_step``)."""
        if self._half is None:
            self._half = Evaluator(replace(self.run, dt=self.run.dt / 2), self.spec, self.samples, None,
                                   threads=self.threads, check_step=False)
        i = int(np.argmin(ev.penalised()))
        half = self._half.evaluate(ev.gains[i:i + 1])
        self.simulations += self.samples.n
        d = step_disagreement(ev, i, half, 0)
        ev.step_check[i] = d
        ev.step_checked = True
        if not d <= TOL_HALF_STEP and not ev.errors[i]:
            ev.errors[i] = (f"integration unreliable: a figure changes by {d:.3g} (relative) at dt / 2 = "
                            f"{self.run.dt / 2:g} s")

    def simulate(self, G: np.ndarray) -> dict[str, Any]:
        """Metrics of every candidate (rows of ``G``) at every sample, one compiled call.

        Parameters
        ----------
        G : ndarray, shape (n, d)
            Candidate gains.
        """
        from idkit.simulation.runner import simulate_samples

        n, S = G.shape[0], self.samples.n
        params = {k: np.tile(np.asarray(v, float), n) for k, v in self.samples.values.items()}
        gains = {g: np.repeat(G[:, j], S) for j, g in enumerate(self.spec.names)}
        self.simulations += n * S
        return simulate_samples(self.aug, params=params, gains=gains, threads=self.threads)

    def _terms(self, met: Mapping[str, Any], n: int) -> dict[str, np.ndarray]:
        S, T = self.samples.n, float(self.run.t_final)
        out = {}
        for term in self.spec.terms:
            if term.kind in ("ise", "iae", "itae"):
                key = term.signal if term.kind == "ise" else f"__{term.kind}_{term.signal}"
                v = np.asarray(met["tracking_rmse"][key], float) ** 2 * T
            elif term.kind == "effort":
                v = np.asarray(met["control_energy"][term.signal], float)
            elif term.signal in met["constraint_max"]:
                v = np.asarray(met["constraint_max"][term.signal], float)
            else:
                v = np.asarray(met["state_max_abs"][term.signal], float)
            out[term.label] = v.reshape(n, S)
        return out

    def _constraints(self, met: Mapping[str, Any], n: int) -> dict[str, np.ndarray]:
        out = {}
        for name, lim in met["limits"].items():
            if name in self.added:
                continue
            mx = np.asarray(met["constraint_max"][name], float).reshape(n, self.samples.n)
            out[f"|{name}| <= {lim:g}"] = np.where(np.isfinite(mx), 1.0 - mx / float(lim), -math.inf)
        return out

    def _conditions(self, G: np.ndarray) -> tuple[dict[str, np.ndarray], list[str | None], set[str]]:
        rows: list[dict[str, float]] = []
        loose: set[str] = set()
        errors: list[str | None] = []
        for g in G:
            if self.problem_of is None:
                rows.append({})
                errors.append(None)
                continue
            try:
                problem = self.problem_of(dict(zip(self.spec.names, map(float, g))))
                rows.append(condition_margins(problem))
                loose |= non_strict(problem)
                errors.append(None)
            except IdkitError as exc:  # the design refuses these gains (its own validation)
                rows.append({})
                errors.append(" ".join(str(exc).split())[:200])
        keys = sorted({k for r in rows for k in r})
        return {k: np.array([r.get(k, -math.inf) for r in rows]) for k in keys}, errors, loose

    def evaluate(self, G: np.ndarray) -> Evaluation:
        """Simulate and measure a batch of candidates (rows of ``G``, in the order of ``spec.gains``).

        Parameters
        ----------
        G : ndarray, shape (n, d)
            Candidate gains.
        """
        G = np.atleast_2d(np.asarray(G, float))
        n = G.shape[0]
        met = self.simulate(G)
        terms = self._terms(met, n)
        per = np.zeros((n, self.samples.n))
        for term in self.spec.terms:
            per = per + term.weight * terms[term.label]
        finite = np.asarray(met["finite"], bool).reshape(n, self.samples.n)
        per = np.where(finite, per, math.inf)
        obj = np.array([risk(per[i], self.spec.risk, self.spec.alpha) for i in range(n)])
        conds, errors, loose = self._conditions(G)
        ev = Evaluation(G, obj, per, terms, self._constraints(met, n), conds, errors, self.spec.safety, loose)
        if self.check_step:
            self._check_best(ev)
        return ev
