"""Standard plots of closed-loop runs (PNG files, bare matplotlib Figures, no pyplot).

:func:`plot_runs` writes the figures of ``idkit simulate``; :func:`plot_result`
draws one :class:`~idkit.simulation.runner.SimulationResult` (states grouped by
unit, one panel per unit) for notebooks.  Rules shared by every figure
(:mod:`idkit.reporting.style`): a title naming the run, axis labels with the
units the plant and controller declare (:func:`idkit.reporting.units.run_units`),
legends outside the axes, each constraint drawn as a labelled limit line with
the times it is exceeded shaded and the worst value named, and the transient
window (excluded from ``tracking_max_after_transient``) shaded grey.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from idkit.reporting.style import group_by_unit, legend_outside, new_figure, save_png, true_intervals
from idkit.reporting.units import label, run_units

__all__ = ["plot_runs", "plot_result", "plot_compare", "draw_time_panel", "plot_box_envelope", "quantity"]

_MAX_CONTROLLER_PANELS = 8


def quantity(names: Sequence[str]) -> str:
    """Y-axis quantity of a panel: the names when one or two, else ``"value"`` (the legend names the curves)."""
    return ", ".join(names) if len(names) <= 2 else "value"


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def draw_time_panel(ax: Any, curves: Sequence[tuple[str, np.ndarray, np.ndarray]], *, unit: str | None,
                    ylabel: str, limits: Mapping[str, float] | None = None, transient: float | None = None,
                    dashed: Sequence[tuple[str, np.ndarray, np.ndarray]] = ()) -> list[str]:
    """Draw curves against time on ``ax`` with limits, violations and the transient window.

    Parameters
    ----------
    ax : matplotlib Axes
        Where to draw.
    curves : sequence of (label, t, y)
        Solid curves; a label that is a key of ``limits`` is checked against it.
    unit : str or None
        Unit of every curve (shown on the y label).
    ylabel : str
        Quantity name of the y axis.
    limits : mapping, optional
        ``curve key -> limit``: ``+-limit`` drawn as labelled red lines; where
        ``|y| > limit`` the curve is overdrawn in red and the times shaded.
        A curve's key is its label up to the first ``" ("``.
    transient : float, optional
        Transient window ``[0, transient]`` shaded grey.
    dashed : sequence of (label, t, y)
        Curves drawn dashed black (references).

    Returns
    -------
    list of str
        One sentence per violated limit (``"x2: max |x2| = 1.83 > 1.5"``).
    """
    limits = dict(limits or {})
    notes: list[str] = []
    t_end = max((float(t[-1]) for _, t, _ in list(curves) + list(dashed) if len(t)), default=None)
    if transient and t_end is not None:
        ax.axvspan(0.0, min(transient, t_end), color="0.88", lw=0, zorder=0, label=f"transient (0-{transient:g} s, not in max |e|)")
    for lab, t, y in dashed:
        ax.plot(t, y, "k--", lw=1.0, label=lab)
    shaded = False
    by_limit: dict[float, list[str]] = {}
    for lab, _, _ in curves:
        key = lab.split(" (")[0]
        if key in limits and key not in by_limit.setdefault(float(limits[key]), []):
            by_limit[float(limits[key])].append(key)
    for lim, keys in by_limit.items():
        for s in (-1, 1):
            ax.axhline(s * lim, color="tab:red", ls=":", lw=1.2,
                       label=f"limit |{'|, |'.join(keys)}| <= {_fmt(lim)}"
                       + (f" {unit}" if unit and unit != "-" else "") if s > 0 else None)
    for lab, t, y in curves:
        ax.plot(t, y, lw=1.1, label=lab)
        key = lab.split(" (")[0]
        if key in limits:
            lim = float(limits[key])
            over = np.abs(np.asarray(y, dtype=float)) > lim
            if over.any():
                worst = float(np.nanmax(np.abs(y)))
                ax.plot(t, np.where(over, y, np.nan), color="tab:red", lw=2.2,
                        label=f"{key} violates the limit (max {_fmt(worst)})")
                for a, b in true_intervals(over, t):
                    ax.axvspan(a, max(b, a + 1e-12), color="tab:red", alpha=0.12, lw=0,
                               label=None if shaded else "time over the limit")
                    shaded = True
                notes.append(f"{key}: max |{key}| = {_fmt(worst)} > {_fmt(lim)}")
    ax.set_ylabel(label(ylabel, unit))
    ax.grid(True, alpha=0.3)
    legend_outside(ax)
    return notes


def _title(results: Sequence[Any], runs: Sequence[Any] | None, what: str) -> str:
    labels = ", ".join(r.label for r in results)
    if runs:
        r0 = runs[0]
        return f"{what}: {r0.plant.name} plant, runs {labels}"
    return f"{what}: runs {labels}"


def plot_runs(results: Sequence[Any], outputs: dict[str, dict[str, np.ndarray]],
              references: Sequence[str], limits: dict[str, float], out_dir: str | Path, *,
              runs: Sequence[Any] | None = None, units: Mapping[str, str] | None = None) -> list[Path]:
    """Write outputs-vs-references, tracking-error, input, constrained-signal and state plots.

    Files: ``outputs.png``, ``tracking_error.png`` (when the runs have
    tracking errors), ``control_input.png``, ``constrained_signals.png`` (limited
    signals that are neither states nor inputs), ``states.png`` (every plant
    state, one panel per unit and magnitude) and ``controller_states.png``
    (controller states; at most 8 panels, the title says how many are left out
    and that ``trajectory.csv`` has them all).  Without ``runs`` plant and
    controller states cannot be told apart: every state goes to ``states.png``.

    Parameters
    ----------
    results : sequence of SimulationResult
        Runs to overlay (same plant).
    outputs : dict
        Per run label, plant outputs name -> trajectory.
    references : sequence of str
        Names of reference signals recorded in the results.
    limits : dict
        State/input/signal name -> limit ``|name| <= limit``.
    out_dir : path
        Directory for the PNG files.
    runs : sequence of Run, optional
        The runs of ``results`` (units and the plant name are taken from the first).
    units : mapping, optional
        ``name -> unit`` overriding those of ``runs``.

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out_dir)
    files: list[Path] = []
    first = results[0]
    u: dict[str, str] = dict(run_units(runs[0])) if runs else {}
    u.update(units or {})
    transient = float(first.metrics.get("transient_s") or 0.0) or None
    violations: list[str] = []

    def stacked(panels: Sequence[tuple[str | None, list[str]]], trace: Callable[[Any, str], np.ndarray | None],
                name: str, what: str, *, refs: Mapping[str, list[str]] | None = None,
                note: str = "") -> None:
        fig = new_figure(9.5, 1.2 + 2.3 * len(panels))
        axes = fig.subplots(len(panels), 1, squeeze=False, sharex=True)[:, 0]
        for ax, (unit, names) in zip(axes, panels):
            curves = []
            for r in results:
                for n in names:
                    y = trace(r, n)
                    if y is not None:
                        curves.append((n if len(results) == 1 else f"{n} ({r.label})", r.time, y))
            dashed = [(f"{n} (reference)", first.time, first.signals[n]) for n in (refs or {}).get(unit or "", [])
                      if n in first.signals]
            violations.extend(draw_time_panel(ax, curves, unit=unit, ylabel=quantity(names), limits=limits,
                                              transient=transient, dashed=dashed))
        axes[-1].set_xlabel("t [s]")
        fig.suptitle(_title(results, runs, what) + (f"\n{note}" if note else ""), fontsize=10)
        files.append(save_png(fig, out / name))

    # outputs against references, one panel per unit
    out_names = list(dict.fromkeys(n for r in results for n in outputs.get(r.label, {})))
    if out_names:
        ref_by_unit: dict[str, list[str]] = {}
        for n in references:
            ref_by_unit.setdefault(u.get(n, ""), []).append(n)
        panels = group_by_unit(out_names, u)
        if not any((p[0] or "") in ref_by_unit for p in panels) and references:
            ref_by_unit = {(panels[0][0] or ""): list(references)}  # unit unknown: draw beside the first output
        stacked(panels, lambda r, n: outputs.get(r.label, {}).get(n), "outputs.png",
                "Plant outputs and references", refs=ref_by_unit)
    # tracking errors
    err_names = list(first.metrics.get("tracking_rmse", {}))
    err_names = [n for n in err_names if n in first.signals]
    if err_names:
        stacked(group_by_unit(err_names, u), lambda r, n: r.signals.get(n), "tracking_error.png", "Tracking errors")
    # control inputs
    stacked(group_by_unit(first.input_names, u), lambda r, n: r.inputs[:, r.input_names.index(n)]
            if n in r.input_names else None, "control_input.png", "Control inputs")
    # monitored signals that are neither states nor inputs (e.g. the applied voltage u = sat(v))
    sig_lim = [n for n in limits if n in first.signals and n not in first.state_names and n not in first.input_names]
    if sig_lim:
        stacked(group_by_unit(sig_lim, u), lambda r, n: r.signals.get(n), "constrained_signals.png",
                "Constrained signals")
    # every plant state, grouped by unit and magnitude
    plant_names = list(runs[0].plant.state_names) if runs else [n for n in first.state_names]
    ctrl_names = list(runs[0].controller.state_names) if runs else []
    scale = {n: float(np.nanmax(np.abs(first.state(n)))) if first.time.size else 0.0 for n in first.state_names}

    def state_trace(r: Any, n: str) -> np.ndarray | None:
        return r.state(n) if n in r.state_names else None

    stacked(group_by_unit(plant_names, u, scale), state_trace, "states.png", "Plant states")
    ctrl_names = [n for n in ctrl_names if n in first.state_names]
    if ctrl_names:
        panels = group_by_unit(ctrl_names, u, scale)
        left = panels[_MAX_CONTROLLER_PANELS:]
        n_left = sum(len(p[1]) for p in left)
        note = (f"{n_left} of {len(ctrl_names)} controller states not drawn; all are in the trajectory CSV"
                if n_left else "")
        stacked(panels[:_MAX_CONTROLLER_PANELS], state_trace, "controller_states.png",
                "Controller states", note=note)
    return files


def plot_result(result: Any, names: Sequence[str] | None = None, *, run: Any = None,
                units: Mapping[str, str] | None = None, limits: Mapping[str, float] | None = None) -> Any:
    """One run's states (or ``names``) against time, one panel per unit; returns the Figure.

    Parameters
    ----------
    result : SimulationResult
        The run.
    names : sequence of str, optional
        States, inputs, outputs or signals to draw (default: the plant states
        when ``run`` is given, else every state).
    run : Run, optional
        Source of the units, the plant name and the constraints.
    units : mapping, optional
        ``name -> unit`` (overrides those of ``run``).
    limits : mapping, optional
        ``name -> limit`` (default: the constraints in ``result.metrics``).

    Returns
    -------
    matplotlib.figure.Figure
    """
    u: dict[str, str] = dict(run_units(run)) if run is not None else {}
    u.update(units or {})
    if names is None:
        names = list(run.plant.state_names) if run is not None else list(result.state_names)
    cols, arrays = result.columns()
    table = dict(zip(cols, arrays))
    missing = [n for n in names if n not in table]
    if missing:
        raise KeyError(f"{missing[0]!r} is not recorded in run {result.label!r}")
    lims = dict(limits) if limits is not None else {c["name"]: c["limit"]
                                                    for c in result.metrics.get("constraints", [])}
    scale = {n: float(np.nanmax(np.abs(table[n]))) if len(table[n]) else 0.0 for n in names}
    panels = group_by_unit(list(names), u, scale)
    fig = new_figure(9.0, 1.1 + 2.2 * len(panels))
    axes = fig.subplots(len(panels), 1, squeeze=False, sharex=True)[:, 0]
    transient = float(result.metrics.get("transient_s") or 0.0) or None
    refs = {n for n, _ in run.controller.reference_names} if run is not None else set()
    for ax, (unit, group) in zip(axes, panels):
        draw_time_panel(ax, [(n, result.time, table[n]) for n in group if n not in refs], unit=unit,
                        ylabel=quantity(group), limits=lims, transient=transient,
                        dashed=[(f"{n} (reference)", result.time, table[n]) for n in group if n in refs])
    axes[-1].set_xlabel("t [s]")
    who = f"{run.controller.name} on {run.plant.name}, " if run is not None else ""
    fig.suptitle(f"Run {result.label}: {who}{len(names)} signals, one panel per unit"
                 + (" and magnitude" if len(panels) > len({u for u, _ in panels}) else ""), fontsize=10)
    return fig


def plot_box_envelope(center: Any, corners: Sequence[Any], out_dir: str | Path, *, run: Any = None,
                      limits: Mapping[str, float] | None = None, name: str = "box_envelope.png") -> Path:
    """The runs at the corners of a certified gain box as an envelope around the design point's run.

    One panel per tracking error, plant input and plant state: the design
    point's trajectory as a line, the pointwise minimum and maximum over the
    corner runs shaded (each corner also drawn thinly), limits as dashed lines.

    Parameters
    ----------
    center : SimulationResult
        The run at the design point.
    corners : sequence of SimulationResult
        The runs at the box corners (on the same time grid as ``center``).
    out_dir : path
        Directory of the PNG.
    run : Run, optional
        The design point's run (units and plant states are taken from it).
    limits : mapping, optional
        ``name -> limit`` drawn as ``+-limit``.
    name : str
        File name.

    Returns
    -------
    Path
        The file written.
    """
    u: dict[str, str] = dict(run_units(run)) if run is not None else {}
    err_names = [n for n in center.metrics.get("tracking_rmse", {}) if n in center.signals]
    plant = list(run.plant.state_names) if run is not None else list(center.state_names[:8])

    def traces(r: Any) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {n: np.asarray(r.signals[n], float) for n in err_names if n in r.signals}
        for n in r.input_names:
            out[n] = r.inputs[:, r.input_names.index(n)]
        for n in plant:
            if n in r.state_names:
                out[n] = r.state(n)
        return out

    c = traces(center)
    cs = [traces(r) for r in corners]
    names = list(c)
    fig = new_figure(9.5, 1.0 + 1.9 * len(names))
    axes = fig.subplots(len(names), 1, squeeze=False, sharex=True)[:, 0]
    for ax, n in zip(axes, names):
        ys = [t[n] for t in cs if n in t and t[n].shape == c[n].shape]
        if ys:
            Y = np.vstack(ys)
            finite = np.all(np.isfinite(Y), axis=0)
            lo = np.where(finite, np.nanmin(np.where(np.isfinite(Y), Y, np.nan), axis=0), np.nan)
            hi = np.where(finite, np.nanmax(np.where(np.isfinite(Y), Y, np.nan), axis=0), np.nan)
            ax.fill_between(center.time, lo, hi, color="tab:blue", alpha=0.25, lw=0,
                            label=f"envelope of {len(ys)} corner runs")
            for y in ys:
                ax.plot(center.time, y, color="tab:blue", lw=0.3, alpha=0.4)
        ax.plot(center.time, c[n], color="k", lw=1.1, label="design point")
        lim = (limits or {}).get(n)
        if lim is not None:
            for s in (-1, 1):
                ax.axhline(s * lim, color="tab:red", ls="--", lw=0.8)
        ax.set_ylabel(label(n, u.get(n)))
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{center.label}: the design point and the corners of the certified gain box", fontsize=10)
    return save_png(fig, Path(out_dir) / name)


def plot_compare(runs: Sequence[tuple[Any, Any]], names: Sequence[str], *, title: str = "") -> Any:
    """Several runs overlaid, one panel per name (e.g. the tracking error of a controller and its baselines).

    Parameters
    ----------
    runs : sequence of (Run, SimulationResult)
        The runs (as returned by :func:`idkit.simulate`); units come from the first.
    names : sequence of str
        Recorded names to draw (a run that lacks one is left out of that panel).
    title : str
        Figure title (default: the names and the plant).

    Returns
    -------
    matplotlib.figure.Figure
    """
    u = run_units(runs[0][0])
    lims = {c["name"]: c["limit"] for c in runs[0][1].metrics.get("constraints", [])}
    transient = float(runs[0][1].metrics.get("transient_s") or 0.0) or None
    fig = new_figure(9.5, 1.1 + 2.3 * len(names))
    axes = fig.subplots(len(names), 1, squeeze=False, sharex=True)[:, 0]
    for ax, n in zip(axes, names):
        curves = []
        for run, res in runs:
            cols, arrays = res.columns()
            table = dict(zip(cols, arrays))
            if n in table:
                curves.append((f"{n} ({run.label})", res.time, table[n]))
        draw_time_panel(ax, curves, unit=u.get(n), ylabel=n, limits=lims, transient=transient)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title or f"{', '.join(names)}: runs {', '.join(r.label for r, _ in runs)} on {runs[0][0].plant.name}",
                 fontsize=10)
    return fig
