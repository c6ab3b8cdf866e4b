"""A Monte Carlo study of one closed loop, as ``import idkit`` exposes it: :func:`montecarlo`.

>>> import idkit
>>> mc = idkit.montecarlo("design/sun2018_blf.toml", samples=200, seed=2018,
...                       gains={"k1": (0.5, 8.0), "k2": (0.5, 8.0)},
...                       tracking_bounds={"e": 0.1})                     # doctest: +SKIP
>>> print(mc.summary())                                                   # doctest: +SKIP
>>> mc.plot()                                                             # doctest: +SKIP

It is the same computation as ``idkit montecarlo`` (one compiled call over each chunk of
samples, :func:`idkit.simulation.montecarlo.run_local`) and returns a :class:`MonteCarloStudy`
with ``.summary()``, ``.to_pandas()`` (one row per sample), ``.plot()`` and ``_repr_html_``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from idkit.errors import DataError, DesignError

__all__ = ["MonteCarloStudy", "montecarlo"]


@dataclass(frozen=True)
class MonteCarloStudy:
    """A closed loop run over sampled plant parameters and gains, with pass rates of its requirements.

    Attributes
    ----------
    run : Run
        The closed loop that was sampled (at the design's values).
    result : MonteCarloResult
        Per-sample metrics (``result.metrics``), the samples (``result.samples``), wall time.
    stats : dict
        :func:`idkit.simulation.montecarlo.summarize` of the metrics: fraction finite, each
        constraint's and each bound's fraction met, quantiles of every metric.
    gain_box : dict
        ``gain -> (lo, hi)`` the gains were drawn in (empty: the design's gains).
    """

    run: Any
    result: Any
    stats: dict[str, Any]
    gain_box: dict[str, tuple[float, float]] = field(default_factory=dict)

    @property
    def samples(self) -> Any:
        """The drawn samples (``.params``, ``.gains``: name -> array)."""
        return self.result.samples

    @property
    def meeting_bounds(self) -> np.ndarray:
        """Boolean per sample: finite, and every constraint and requested bound met."""
        from idkit.reporting.study_plots import samples_meeting_bounds

        return samples_meeting_bounds(self.result.metrics, self.stats)

    def summary(self, timing: bool = True) -> str:
        """Pass rates: finite runs, each constraint, each tracking and RMSE bound (with the worst value).

        Parameters
        ----------
        timing : bool
            Include the wall time and the backend (False: only results, e.g. in a stored notebook).
        """
        s = self.stats
        took = f" in {self.result.wall_s:.2f} s ({self.result.backend})" if timing else ""
        lines = [f"{self.result.n} samples of {self.run.label}{took}; finite runs: {100 * s['finite']:.1f} %"]
        for n, c in s.get("constraints", {}).items():
            lines.append(f"  |{n}| <= {c['limit']:g}: met by {100 * c['fraction_met']:.1f} % (worst {c['worst']:.3g})")
        for key, what in (("tracking", "max |{}| after the transient"), ("rmse", "RMSE of {}")):
            for n, c in s.get(key, {}).items():
                lines.append(f"  {what.format(n)} <= {c['bound']:g}: met by {100 * c['fraction_met']:.1f} % "
                             f"(median {c['median']:.3g}, worst {c['worst']:.3g})")
        for n, c in s.get("state_bounds", {}).items():
            lines.append(f"  max |{n}| <= {c['bound']:g}: met by {100 * c['fraction_met']:.1f} %")
        lines.append(f"  every requirement met: {100 * float(np.mean(self.meeting_bounds)):.1f} % of the samples")
        return "\n".join(lines)

    def to_pandas(self) -> Any:
        """One row per sample: the sampled values (``param:``, ``gain:``) and every metric."""
        import pandas as pd

        from idkit.simulation.montecarlo import samples_table

        names, cols = samples_table(self.result.samples, self.result.metrics)
        df = pd.DataFrame(dict(zip(names, cols)))
        df.index.name = "sample"
        return df

    def plot(self, design: Mapping[str, float] | None = None) -> Any:
        """The sampled gains (or parameters) marked by whether every requirement was met; returns the Figure.

        With fewer than two sampled quantities, the histograms of the tracking metrics instead.

        Parameters
        ----------
        design : mapping, optional
            Values drawn as a star (default: the design's own gains and parameters that were sampled).
        """
        from idkit.reporting.study_plots import plot_mc_gains, plot_mc_histograms
        from idkit.reporting.units import run_units

        units = run_units(self.run)
        if design is None:
            own = {**dict(self.run.params), **{g.name: g.nominal for g in self.run.controller.gains}}
            own.update(self.run.gains)
            sampled = set(self.samples.gains) | set(self.samples.params)
            design = {k: float(v) for k, v in own.items() if k in sampled}
        fig = plot_mc_gains(self.samples, self.meeting_bounds, self.gain_box or None, units, design)
        if fig is None:
            fig = plot_mc_histograms(self.result.metrics, self.stats, units, "tracking")
        if fig is None:
            raise DataError("nothing to plot: fewer than two sampled quantities and no tracking error")
        return fig

    def __repr__(self) -> str:
        from idkit.reporting.display import short_repr

        return short_repr("MonteCarloStudy", [repr(self.run.label), f"{self.result.n} samples",
                                              f"finite {100 * self.stats['finite']:.1f} %",
                                              f"all requirements met {100 * float(np.mean(self.meeting_bounds)):.1f} %"])

    def _repr_html_(self) -> str:
        """The summary and the first samples, for Jupyter."""
        from idkit.reporting.display import result_html

        return result_html(f"MonteCarloStudy: {self.run.label}", self.summary(), self.to_pandas(),
                           "every sample: .to_pandas(); figure: .plot()")


def _gain_box(gains: Any, design: str, overrides: Sequence[str]) -> dict[str, tuple[float, float]]:
    """``gain -> (lo, hi)`` from a mapping, or from a certificate (path or object) that verifies for the design."""
    if gains is None:
        return {}
    if isinstance(gains, Mapping):
        box = {str(k): v for k, v in gains.items()}
        source = None
    else:
        from idkit.api import Certificate, verify
        from idkit.jsonio import read_json

        if list(overrides):
            raise DesignError("a certificate's gain box with overrides: certify the overridden design and pass "
                              "that box as a mapping")
        data = gains.data if isinstance(gains, Certificate) else read_json(str(gains), what="certificate")
        source = None if isinstance(gains, Certificate) else str(gains)
        problems = verify(Certificate(data) if source is None else source, design=design)
        if problems:
            raise DataError(f"the certificate does not verify for this design: {problems[0]}", file=source)
        box = dict(((data.get("gain_set") or {}).get("box")) or {})
        if not box:
            raise DataError("the certificate has no verified gain box to sample", file=source, key="gain_set.box")
    out: dict[str, tuple[float, float]] = {}
    for n, iv in box.items():
        try:
            lo, hi = (float(v) for v in iv)
        except (TypeError, ValueError):
            raise DataError(f"gain {n}: needs (lo, hi), got {iv!r}"[:120], file=source, key=f"gain_set.box.{n}") from None
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
            raise DataError(f"gain {n}: needs finite lo <= hi, got ({lo}, {hi})", file=source, key=f"gain_set.box.{n}")
        out[n] = (lo, hi)
    return out


def _draw(samples: int, seed: int, spec: Any, vary: Sequence[str], params: Any,
          box: Mapping[str, tuple[float, float]]) -> Any:
    """The samples: varied design keys (``vary``) or an identification's distribution (``params``), and the box."""
    from idkit.simulation.montecarlo import check_seed, draw_samples, draw_varied, parameter_distribution, parse_vary

    check_seed(seed)
    if samples < 1:
        raise DesignError(f"samples must be at least 1, got {samples}")
    if vary and params is not None:
        raise DesignError("vary and params are exclusive: either design keys or the identified distribution")
    if vary:
        return draw_varied(samples, seed, spec, [parse_vary(v, option="vary") for v in vary], box)[0]
    dist = None
    if params is not None:
        from idkit.jsonio import read_json
        from idkit.results import load_result

        load_result(str(params))  # the checks of every result consumer: each estimate inside its own 95 % interval
        doc = read_json(str(params), what="identification result")
        dist = parameter_distribution(doc, file=str(params))
    return draw_samples(samples, seed, dist, box)


def montecarlo(design: str | Path, *, samples: int, seed: int, gains: Any = None, vary: Sequence[str] = (),
               params: str | Path | None = None, overrides: Sequence[str] = (), run: str | None = None,
               t_final: float | None = None, tracking_bounds: Mapping[str, float] | None = None,
               rmse_bounds: Mapping[str, float] | None = None, state_bounds: Mapping[str, float] | None = None,
               progress: bool = True, compile: bool | None = None, threads: int = 2,
               chunk_size: int | None = None) -> MonteCarloStudy:
    """Run one closed loop of a design over sampled parameters and gains (``idkit montecarlo``).

    Parameters
    ----------
    design : path
        Design file (TOML).
    samples : int
        Number of samples.
    seed : int
        Seed of the draws (the same seed gives the same samples).
    gains : mapping or certificate, optional
        Gains drawn uniformly in a box: ``{gain: (lo, hi)}``, or a certificate (``cert.json`` or a
        :class:`~idkit.api.Certificate`) whose verified box is used after it verifies for ``design``.
    vary : sequence of str, optional
        Design keys drawn per sample, ``"plant.theta1=uniform:0.05:0.15"`` or ``"...=normal:MU:SD"``.
    params : path, optional
        An identification result: its parameters are drawn from its estimate and covariance
        (truncated normal), as the pipeline does; exclusive with ``vary``.
    overrides : sequence of str
        ``table.key=value`` items.
    run : str, optional
        Label of the design's run to sample (default: the first).
    t_final : float, optional
        Horizon of each sample [s] (default: the design's).
    tracking_bounds, rmse_bounds, state_bounds : mapping, optional
        ``{error: bound}`` on max |e| after the transient, on the RMSE, ``{state: bound}`` on max |state|.
    progress : bool
        A progress bar on stderr (:mod:`idkit.progress`).
    compile : bool or None
        Compile the closed loop with the C compiler (None: when one is present).
    threads : int
        Threads of each compiled call.
    chunk_size : int, optional
        Samples per compiled call (default: about ``samples / 10``).

    Returns
    -------
    MonteCarloStudy
        ``.summary()``, ``.to_pandas()`` (one row per sample), ``.plot()``, ``.stats``, ``.meeting_bounds``.

    Raises
    ------
    DesignError, DataError
        Bad design, option, certificate or result; an unknown error name in a bound.
    """
    from idkit.simulation.montecarlo import RunSpec, run_local, summarize

    from idkit.identified import design_sets

    design = str(design)
    overrides = design_sets(design, overrides, params)  # the result is the design's, as certify/simulate read it
    spec = RunSpec.from_file(design, list(overrides), label=run, t_final=t_final)
    the_run = spec.build()
    for what, bounds in (("tracking_bounds", tracking_bounds), ("rmse_bounds", rmse_bounds)):
        unknown = sorted(set(bounds or {}) - set(the_run.errors))
        if unknown:
            raise DesignError(f"{what}: no tracking error {unknown[0]!r} (errors: {sorted(the_run.errors)})")
    box = _gain_box(gains, design, overrides)
    drawn = _draw(samples, seed, spec, vary, params, box)
    res = run_local(spec, drawn, chunk_size=chunk_size, progress=progress, compile=compile, threads=threads)
    stats = summarize(res, tracking_bounds=tracking_bounds, rmse_bounds=rmse_bounds, state_bounds=state_bounds)
    return MonteCarloStudy(the_run, res, stats, box)
