"""The envelope figure of ``idkit montecarlo``: re-simulated samples around the design point's run.

A Monte Carlo keeps metrics only (no trajectories); :func:`plot_mc_envelope` draws the
trajectories of a few samples simulated again with recording (the first ones drawn, which are a
random subset, and the worst sample of each constraint), shaded between their pointwise minimum
and maximum, the design point's run as a black line and each limit as a dashed red line.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from idkit.reporting.style import legend_outside, new_figure, save_png
from idkit.reporting.units import label, run_units

__all__ = ["plot_mc_envelope"]


def _traces(res: Any, errors: Sequence[str], states: Sequence[str]) -> dict[str, np.ndarray]:
    out = {n: np.asarray(res.signals[n], float) for n in errors if n in res.signals}
    for j, n in enumerate(res.input_names):
        out[n] = np.asarray(res.inputs[:, j], float)
    out.update({n: res.state(n) for n in states if n in res.state_names})
    return out


def plot_mc_envelope(center: Any, samples: Sequence[Any], path: str | Path, *, run: Any,
                     limits: Mapping[str, float] | None = None, n_total: int | None = None) -> Path:
    """Write the envelope of re-simulated Monte Carlo samples around the design point's run.

    Parameters
    ----------
    center : SimulationResult
        The run at the design values.
    samples : sequence of SimulationResult
        Re-simulated samples (same time grid as ``center``).
    path : path
        The PNG written.
    run : Run
        The design point's run (units, tracking errors, plant states).
    limits : mapping, optional
        ``signal -> limit`` drawn as ``+-limit``.
    n_total : int, optional
        Number of samples of the whole study (named in the title).

    Returns
    -------
    Path
        The file written.
    """
    units = run_units(run)
    errors = [n for n in center.metrics.get("tracking_rmse", {})]
    c = _traces(center, errors, run.plant.state_names)
    rest = [_traces(r, errors, run.plant.state_names) for r in samples]
    fig = new_figure(10.0, 1.0 + 1.9 * len(c))
    axes = fig.subplots(len(c), 1, squeeze=False, sharex=True)[:, 0]
    for ax, (name, y0) in zip(axes, c.items()):
        ys = [t[name] for t in rest if name in t and t[name].shape == y0.shape]
        if ys:
            Y = np.vstack(ys)
            with np.errstate(invalid="ignore"):
                ax.fill_between(center.time, np.nanmin(Y, axis=0), np.nanmax(Y, axis=0), color="tab:blue",
                                alpha=0.25, lw=0, label=f"min-max of {len(ys)} re-simulated samples")
        ax.plot(center.time, y0, color="k", lw=1.0, label="design point")
        lim = (limits or {}).get(name)
        if lim is not None:
            ax.axhline(lim, color="tab:red", ls="--", lw=0.8, label=f"limit +-{lim:g}")
            ax.axhline(-lim, color="tab:red", ls="--", lw=0.8)
        ax.set_ylabel(label(name, units.get(name)))
        ax.grid(True, alpha=0.3)
        legend_outside(ax)
    axes[-1].set_xlabel("t [s]")
    total = f" of {n_total}" if n_total else ""
    fig.suptitle(f"{run.label}: Monte Carlo envelope ({len(samples)}{total} samples re-simulated with their "
                 "trajectories; the first drawn and the worst of each constraint)", fontsize=10)
    return save_png(fig, Path(path))
