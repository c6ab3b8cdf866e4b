"""Standard plots of a closed-loop run (PNG files, drawn without pyplot)."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from idkit.simulation.runner import SimulationResult

__all__ = ["plot_runs"]


def plot_runs(results: Sequence[SimulationResult], outputs: dict[str, dict[str, np.ndarray]],
              references: Sequence[str], limits: dict[str, float], out_dir: str | Path) -> list[Path]:
    """Write output-vs-reference, tracking-error, control-input, constrained-signal and state plots.

    Parameters
    ----------
    results : sequence of SimulationResult
        Runs to overlay (same plant).
    outputs : dict
        Per run label, plant outputs name -> trajectory.
    references : sequence of str
        Names of reference signals recorded in the results.
    limits : dict
        State/input name -> limit to draw.
    out_dir : path
        Directory for the PNG files.

    Returns
    -------
    list of Path
        The files written.
    """
    from matplotlib.figure import Figure  # no pyplot: the caller's backend is left alone

    def subplots(nrows: int = 1, ncols: int = 1, **kw: Any) -> tuple[Any, Any]:
        squeeze = kw.pop("squeeze", True)
        fig = Figure(figsize=kw.pop("figsize", None))
        return fig, fig.subplots(nrows, ncols, squeeze=squeeze, **kw)

    out = Path(out_dir)
    files: list[Path] = []

    def save(fig, name: str) -> None:
        p = out / name
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        files.append(p)

    first = results[0]
    # outputs against references
    fig, ax = subplots(figsize=(8, 3.5))
    for r in results:
        for n, y in outputs.get(r.label, {}).items():
            ax.plot(r.time, y, label=f"{r.label}: {n}", lw=1)
    for n in references:
        if n in first.signals:
            ax.plot(first.time, first.signals[n], "k--", lw=1, label=n)
    ax.set_xlabel("t [s]")
    ax.set_title("outputs and references")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    save(fig, "outputs.png")
    def stacked(names: Sequence[str], trace: Callable[[SimulationResult, str], np.ndarray | None],
                lims: Mapping[str, float], name: str, limit_label: bool = False) -> None:
        """One panel per name: every run's ``trace`` (skipped where None) and the limits ``+-lims[name]``."""
        fig, axes = subplots(len(names), 1, figsize=(8, 2.4 * len(names)), squeeze=False)
        for ax, n in zip(axes[:, 0], names):
            for r in results:
                y = trace(r, n)
                if y is not None:
                    ax.plot(r.time, y, lw=1, label=r.label)
            if n in lims:
                for s in (-1, 1):
                    ax.axhline(s * lims[n], color="r", ls=":", lw=1,
                               **({"label": "limit" if s > 0 else None} if limit_label else {}))
            ax.set_ylabel(n)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        axes[-1, 0].set_xlabel("t [s]")
        save(fig, name)

    # tracking errors
    err_names = list(first.metrics.get("tracking_rmse", {}))
    if err_names:
        stacked(err_names, lambda r, n: r.signals[n] if n in r.signals else None, {}, "tracking_error.png")
    # control inputs
    stacked(first.input_names, lambda r, n: r.inputs[:, first.input_names.index(n)], limits, "control_input.png")
    # monitored signals that are neither states nor inputs (e.g. the applied voltage u = sat(v))
    sig_lim = [n for n in limits if n in first.signals and n not in first.state_names and n not in first.input_names]
    if sig_lim:
        stacked(sig_lim, lambda r, n: r.signals[n] if n in r.signals else None, limits, "constrained_signals.png")
    # states against constraints; runs of other controllers may lack a controller state
    plant_states = [n for n in first.state_names if n in limits] or first.state_names[: min(4, len(first.state_names))]
    stacked(plant_states, lambda r, n: r.state(n) if n in r.state_names else None, limits, "states.png",
            limit_label=True)
    return files
