"""The plant-parameter samples ``idkit tune`` evaluates every candidate at, and the risk over them.

* ``nominal``: the run's own parameter values only;
* ``corners``: the nominal point and every corner of the 95 % intervals of the identified
  parameters (``--params`` / ``plant.params``), or of ``[tune.uncertainty]`` without a result;
* ``samples:N``: the nominal point and ``N`` draws from the identification's covariance
  (:func:`idkit.simulation.montecarlo.draw_samples`, normal, truncated to the parameters' bounds),
  or uniform draws in ``[tune.uncertainty]``.

The risk measure turns the per-sample values of one candidate into one number: ``worst``
(maximum; a diverged sample is +inf), ``mean``, or ``cvar:ALPHA`` (mean of the worst
``ceil((1 - ALPHA) S)`` samples).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from idkit.errors import DesignError

__all__ = ["ParameterSamples", "parameter_samples", "risk"]


@dataclass(frozen=True)
class ParameterSamples:
    """Plant-parameter values, one column per sample (sample 0 is the nominal point).

    Attributes
    ----------
    values : dict
        Parameter name -> array of shape (S,), only the varied parameters.
    source : str
        Where they come from, in words.
    """

    values: Mapping[str, np.ndarray]
    source: str
    n: int

    def sample(self, i: int) -> dict[str, float]:
        """The parameter overrides of sample ``i``.

        Parameters
        ----------
        i : int
            Sample index.
        """
        return {k: float(v[i]) for k, v in self.values.items()}


def _intervals(report: Any, plant: Any) -> dict[str, tuple[float, float]]:
    iv = dict(report.intervals) if report is not None else {}
    return {k: (float(lo), float(hi)) for k, (lo, hi) in iv.items() if k in plant.parameters and lo < hi}


def _corner_values(nominal: Mapping[str, float], ranges: Mapping[str, tuple[float, float]]) -> dict[str, np.ndarray]:
    names = list(ranges)
    rows = [tuple(nominal[n] for n in names)] + list(itertools.product(*[ranges[n] for n in names]))
    return {n: np.array([r[i] for r in rows], float) for i, n in enumerate(names)}


def _drawn(report: Any, n: int, seed: int, nominal: Mapping[str, float], plant: Any) -> dict[str, np.ndarray]:
    from idkit.jsonio import read_json
    from idkit.simulation.montecarlo import draw_samples, parameter_distribution

    doc = read_json(report.path, what="result file")
    names = [k for k in _intervals(report, plant)]
    bounds = {p.name: (p.lower, p.upper) for p in plant.parameters if p.name in names}
    dist = parameter_distribution(doc, names, bounds=bounds, file=report.path)
    s = draw_samples(n, seed, dist)
    return {k: np.concatenate([[nominal[k]], np.asarray(s.params[k], float)]) for k in s.params}


def parameter_samples(run: Any, mode: str, n: int, seed: int, report: Any = None,
                      uncertainty: Mapping[str, tuple[float, float]] | None = None) -> ParameterSamples:
    """The samples of ``mode`` (``nominal``, ``corners``, ``samples``) around ``run``'s parameters.

    Parameters
    ----------
    run : Run
        The run at the nominal (identified) parameter values.
    mode, n : str, int
        Robustness mode and the number of draws of ``samples``.
    seed : int
        Seed of the draws.
    report : IdentificationReport, optional
        The identification result (its 95 % intervals and covariance).
    uncertainty : mapping, optional
        ``[tune.uncertainty]`` ranges, used when there is no result.

    Raises
    ------
    DesignError
        Robust modes without any uncertainty to vary (key ``tune.robustness``).
    """
    from idkit.simulation.runner import parameter_vector

    names = run.plant.parameters.names
    nominal = dict(zip(names, parameter_vector(run)[:len(names)]))
    if mode == "nominal":
        return ParameterSamples({}, "nominal parameter values", 1)
    ranges = _intervals(report, run.plant) if report is not None else dict(uncertainty or {})
    if not ranges:
        raise DesignError(f"robustness {mode} needs parameter uncertainty: --params result.json (95 % intervals) or "
                          f"[tune.uncertainty] name = [lower, upper]", key="tune.robustness")
    where = f"the 95 % intervals of {report.path}" if report is not None else "[tune.uncertainty]"
    if mode == "corners":
        vals = _corner_values(nominal, ranges)
        return ParameterSamples(vals, f"nominal and the {2 ** len(ranges)} corners of {where} "
                                      f"({', '.join(ranges)})", 1 + 2 ** len(ranges))
    if report is not None:
        vals = _drawn(report, n, seed, nominal, run.plant)
        what = f"nominal and {n} draws from the covariance of {report.path} (seed {seed})"
    else:
        rng = np.random.default_rng(seed)
        vals = {k: np.concatenate([[nominal[k]], rng.uniform(lo, hi, n)]) for k, (lo, hi) in ranges.items()}
        what = f"nominal and {n} uniform draws in {where} (seed {seed})"
    return ParameterSamples(vals, what, n + 1)


def risk(values: np.ndarray, measure: str, alpha: float = 0.9) -> float:
    """One number from the per-sample values of a candidate (NaN counts as +inf).

    Parameters
    ----------
    values : ndarray, shape (S,)
        Per-sample objective values.
    measure : str
        ``worst``, ``mean`` or ``cvar``.
    alpha : float
        CVaR level: the mean of the worst ``ceil((1 - alpha) S)`` samples.
    """
    v = np.where(np.isfinite(values), values, math.inf).astype(float)
    if measure == "worst":
        return float(np.max(v))
    if measure == "mean":
        return float(np.mean(v))
    k = max(1, int(math.ceil((1.0 - alpha) * v.size - 1e-12)))
    return float(np.mean(np.sort(v)[-k:]))
