"""Figures of a tuning: responses tuned vs design, and the convergence history."""
from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["plot_tune", "plot_responses", "plot_convergence"]


def _panels(run: Any, res: Any) -> list[str]:
    """Tracking errors, inputs and the limited plant states (what the objective and constraints read)."""
    names = list(run.errors) + list(run.plant.input_names)
    names += [s.name for s in run.plant.states if s.limit is not None]
    names += [c.signal for c in run.constraints if not c.signal.startswith("__")]
    return list(dict.fromkeys(n for n in names if n in res.signals or n in res.state_names or n in res.input_names))


def _series(res: Any, name: str) -> np.ndarray:
    if name in res.signals:
        return res.signals[name]
    if name in res.state_names:
        return res.state(name)
    return res.inputs[:, res.input_names.index(name)]


def plot_responses(result: Any, fig: Any = None) -> Any:
    """Responses of the design's gains and the tuned gains (nominal, and the tuned worst sample).

    Parameters
    ----------
    result : TuneResult
        The tuning.
    fig : Figure or SubFigure, optional
        Draw there (default: a new figure).
    """
    from idkit.reporting.style import legend_outside, new_figure

    sims = result.simulations_for_plots()
    run0, res0 = sims["design nominal"]
    names = _panels(run0, res0)
    fig = fig or new_figure(9.0, 2.0 * len(names) + 0.5)
    axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
    styles = {"design": ("tab:gray", "-"), "tuned": ("tab:blue", "-")}
    for label, (run, res) in sims.items():
        color, _ = styles[label.split()[0]]
        ls = "-" if "nominal" in label else "--"
        for ax, n in zip(axes, names):
            ax.plot(res.time, _series(res, n), color=color, ls=ls, lw=1.0, label=label)
    limits = {c.signal: c.limit for c in run0.constraints}
    limits.update({s.name: s.limit for s in run0.plant.states if s.limit is not None})
    from idkit.reporting.units import label, run_units

    units = run_units(run0)
    for ax, n in zip(axes, names):
        if n in limits:
            for sgn in (1, -1):
                ax.axhline(sgn * limits[n], color="tab:red", lw=0.8, ls=":")
        ax.set_ylabel(label(n, units.get(n)))
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    legend_outside(axes[0])
    axes[0].set_title("tuned vs design gains (dashed: worst parameter sample of the tuned gains)")
    return fig


def plot_convergence(result: Any, ax: Any = None) -> Any:
    """Best feasible objective (and the batch best) against the number of simulations.

    Parameters
    ----------
    result : TuneResult
        The tuning.
    ax : Axes, optional
        Draw there (default: a new figure).
    """
    from idkit.reporting.style import new_figure

    fig = None
    if ax is None:
        fig = new_figure(6.0, 3.5)
        ax = fig.subplots()
    h = result.record.history
    sims = [r["simulations"] for r in h]
    best = [np.nan if r["best_objective"] is None else r["best_objective"] for r in h]
    ax.plot(sims, best, marker=".", label="best feasible (optimiser)")
    ax.axhline(result.tuned["objective"] or np.nan, color="tab:green", ls="--", lw=0.8, label="tuned, re-simulated")
    if result.start["objective"] is not None:
        ax.axhline(result.start["objective"], color="tab:gray", ls=":", lw=0.8, label="design gains")
    ax.set_xlabel("simulations")
    ax.set_ylabel("objective")
    if np.all(np.asarray([b for b in best if np.isfinite(b)]) > 0) and any(np.isfinite(best)):
        ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{result.method}: {result.status}")
    return fig if fig is not None else ax


def plot_tune(result: Any) -> Any:
    """One figure: the responses and, below, the convergence history.

    Parameters
    ----------
    result : TuneResult
        The tuning.
    """
    from idkit.reporting.style import new_figure

    fig = new_figure(9.0, 9.0)
    top, bottom = fig.subfigures(2, 1, height_ratios=[3, 1.2])
    plot_responses(result, fig=top)
    plot_convergence(result, ax=bottom.subplots())
    return fig

