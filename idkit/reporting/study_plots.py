"""Figures of the design-study report: identification fit and residuals, estimates, nominal run, Monte Carlo.

Each function draws one figure on a bare matplotlib Figure (no pyplot) and
returns it; :func:`idkit.reporting.report.figures` saves them.  Monte Carlo
axes are chosen from the data (log axes when the values are positive and
span decades, so values near 1e-10 are visible); a bound far outside the data
is named in the panel instead of squeezing the data into one bin.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from idkit.reporting.plots import draw_time_panel
from idkit.reporting.style import data_limits, legend_outside, new_figure
from idkit.reporting.units import label

__all__ = ["plot_identified", "plot_fit", "plot_residuals", "plot_nominal", "plot_mc_histograms",
           "plot_mc_gains", "samples_meeting_bounds"]

_FAR = 30.0  # a bound more than this factor beyond the data is named, not drawn


def _u(units: Mapping[str, str] | None, name: str) -> str | None:
    return (units or {}).get(name)


def plot_identified(identification: Mapping[str, Any], units: Mapping[str, str] | None = None) -> Any:
    """Free parameters of an identification: estimate and 95 % interval in their own units, one row each.

    Parameters
    ----------
    identification : dict
        ``result.json`` content (``parameters`` with ``value``, ``ci95``, ``fixed``).
    units : mapping, optional
        ``parameter -> unit`` (default: the ``unit`` stored beside each entry, if any).

    Returns
    -------
    matplotlib.figure.Figure or None
        None when no free parameter has an interval.
    """
    free = [(n, e) for n, e in identification["parameters"].items() if not e.get("fixed") and e.get("ci95")]
    if not free:
        return None
    fig = new_figure(8.0, 0.9 + 0.85 * len(free))
    axes = fig.subplots(len(free), 1, squeeze=False)[:, 0]
    for ax, (n, e) in zip(axes, free):
        v = float(e["value"])
        lo, hi = (float(x) for x in e["ci95"])
        unit = _u(units, n) or e.get("unit")
        ax.errorbar([v], [0], xerr=[[v - lo], [hi - v]], fmt="o", color="C0", capsize=5, label="estimate, 95 % interval")
        rel = 100 * max(v - lo, hi - v) / abs(v) if v else math.nan
        ax.set_yticks([0])
        ax.set_yticklabels([label(n, unit)])
        lim = data_limits([lo, hi, v], pad=0.6)
        if lim:
            ax.set_xlim(*lim)
        ax.text(1.01, 0.5, f"{v:.5g} {'' if unit in (None, '-') else unit}\n95 %: [{lo:.4g}, {hi:.4g}] (+-{rel:.2g} %)",
                transform=ax.transAxes, fontsize=7.5, va="center")
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4), useOffset=False)
        ax.grid(True, axis="x", alpha=0.3)
    axes[-1].set_xlabel("value, in the unit named on the left of each row")
    fig.suptitle(f"Identified parameters of {identification.get('model', '?')}: estimate and 95 % interval "
                 "(each row in its own unit)", fontsize=10)
    return fig


def plot_fit(time: np.ndarray, measured: Mapping[str, np.ndarray], predicted: Mapping[str, np.ndarray], *,
             units: Mapping[str, str] | None = None, noise_std: Mapping[str, float] | None = None,
             nrmse: Mapping[str, float] | None = None, title: str = "", errors: bool = False) -> Any:
    """Measured outputs against the model simulated with the estimates, one panel per output.

    Parameters
    ----------
    time : ndarray
        Sample times [s].
    measured, predicted : mapping
        ``output -> ndarray``.
    units : mapping, optional
        ``output -> unit``.
    noise_std : mapping, optional
        Estimated noise standard deviation per output (named in the legend).
    nrmse : mapping, optional
        NRMSE [%] per output (named in the legend).
    title : str
        Figure title.
    errors : bool
        Also draw each output's error (measured - simulated) on an axis of its own below it
        (its scale is that of the error, not of the signal).

    Returns
    -------
    matplotlib.figure.Figure
    """
    names = list(measured)
    rows = 2 * len(names) if errors else len(names)
    fig = new_figure(9.5, 1.0 + (1.6 if errors else 2.0) * rows)
    axes = fig.subplots(rows, 1, squeeze=False, sharex=True,
                        gridspec_kw={"height_ratios": [2, 1] * len(names)} if errors else None)[:, 0]
    for k, n in enumerate(names):
        ax = axes[2 * k] if errors else axes[k]
        unit = _u(units, n)
        ax.plot(time, measured[n], color="0.55", lw=0.6, label="measured")
        ax.plot(time, predicted[n], color="C1", lw=1.0, label="simulated with the estimates")
        rmse = float(np.sqrt(np.mean((np.asarray(measured[n]) - np.asarray(predicted[n])) ** 2)))
        uu = "" if unit in (None, "-") else f" {unit}"
        extra = f"RMSE {rmse:.3g}{uu}"
        if noise_std and n in noise_std:
            extra += f", noise std {noise_std[n]:.3g}{uu}"
        if nrmse and n in nrmse:
            extra += f", NRMSE {nrmse[n]:.3g} %"
        ax.plot([], [], " ", label=extra)
        ax.set_ylabel(label(n, unit))
        ax.grid(True, alpha=0.3)
        legend_outside(ax)
        if errors:
            axe = axes[2 * k + 1]
            axe.plot(time, np.asarray(measured[n], float) - np.asarray(predicted[n], float), color="C3", lw=0.6,
                     label="measured - simulated")
            axe.axhline(0.0, color="0.5", lw=0.6)
            axe.set_ylabel(label(f"error {n}", unit))
            axe.grid(True, alpha=0.3)
            legend_outside(axe)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title or "Identification: measured outputs and the model simulated with the estimates", fontsize=10)
    return fig


def plot_residuals(time: np.ndarray, measured: Mapping[str, np.ndarray], predicted: Mapping[str, np.ndarray], *,
                   units: Mapping[str, str] | None = None, analysis: Mapping[str, Any] | None = None,
                   cross: bool = False, title: str = "") -> Any:
    """Residuals (measured - simulated) over time and their autocorrelation with the 99 % whiteness band.

    Parameters
    ----------
    time : ndarray
        Sample times [s].
    measured, predicted : mapping
        ``output -> ndarray``.
    units : mapping, optional
        ``output -> unit``.
    analysis : mapping, optional
        ``output -> residual analysis`` of ``result.json`` (``residuals.datasets[i].outputs``):
        its ``autocorrelation`` (lags, values, bound99) and ``whiteness`` are drawn;
        without it the autocorrelation is computed here with the band 2.58/sqrt(N).
    cross : bool
        Also draw the analysis' cross-correlation of each residual with each input (one column per
        input, with its 99 % band): a model that leaves input-driven behaviour unexplained shows there.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    names = list(measured)
    inputs = _cross_inputs(analysis, names) if cross else []
    ncol = 2 + len(inputs)
    fig = new_figure(10.0 + 3.0 * len(inputs), 1.0 + 2.0 * len(names))
    axes = fig.subplots(len(names), ncol, squeeze=False, gridspec_kw={"width_ratios": [2.2] + [1] * (ncol - 1)})
    for i, n in enumerate(names):
        unit = _u(units, n)
        r = np.asarray(measured[n], float) - np.asarray(predicted[n], float)
        ax = axes[i, 0]
        ax.plot(time, r, lw=0.5, color="C0")
        ax.set_ylabel(label(f"residual {n}", unit))
        ax.grid(True, alpha=0.3)
        a = dict((analysis or {}).get(n, {}))
        ac = a.get("autocorrelation")
        if ac:
            lags, vals, band = np.asarray(ac["lags"]), np.asarray(ac["values"]), float(ac["bound99"])
        else:
            rc = r - r.mean()
            den = float(np.dot(rc, rc)) or 1.0
            lags = np.arange(0, min(26, r.size))
            vals = np.array([float(np.dot(rc[: r.size - k], rc[k:])) / den for k in lags])
            band = 2.576 / math.sqrt(max(r.size, 1))
        ax2 = axes[i, 1]
        ax2.vlines(lags, 0, vals, color="C0", lw=1.2)
        ax2.axhspan(-band, band, color="tab:green", alpha=0.15, label=f"99 % band of white noise (+-{band:.2g})")
        wt = a.get("whiteness") or {}
        verdict = f"{wt.get('test', 'whiteness')} p = {wt['p_value']:.2g}: " \
                  f"{'white' if wt.get('white') else 'NOT white'}" if "p_value" in wt else ""
        ax2.set_title(f"autocorrelation of the residual of {n}" + (f"\n{verdict}" if verdict else ""), fontsize=8)
        ax2.set_xlabel("lag [samples]")
        lim = data_limits(list(vals[1:]) if len(vals) > 1 else [0.0], include=[-band, band], pad=0.2)
        if lim:
            ax2.set_ylim(lim[0], max(lim[1], 1.05 if len(vals) and vals[0] > 0.9 else lim[1]))
        ax2.grid(True, alpha=0.3)
        if i == 0:
            ax2.legend(fontsize=7, loc="upper right")
        for c, un in enumerate(inputs):
            _draw_cross(axes[i, 2 + c], ((a.get("cross_correlation") or {}).get(un) or {}), n, un)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title or "Identification residuals: measured minus simulated, and their autocorrelation",
                 fontsize=10)
    return fig


def _cross_inputs(analysis: Mapping[str, Any] | None, names: Sequence[str]) -> list[str]:
    """Inputs with a cross-correlation in the analysis of any of ``names``, in first-seen order."""
    seen: list[str] = []
    for n in names:
        for un in ((analysis or {}).get(n) or {}).get("cross_correlation") or {}:
            if un not in seen:
                seen.append(un)
    return seen


def _draw_cross(ax: Any, xc: Mapping[str, Any], output: str, inp: str) -> None:
    """One cross-correlation panel: stems over the lags, the 99 % band shaded."""
    if not xc:
        ax.set_axis_off()
        return
    lags, vals, band = np.asarray(xc["lags"]), np.asarray(xc["values"]), float(xc["bound99"])
    ax.vlines(lags, 0, vals, color="C0", lw=1.0)
    ax.axhspan(-band, band, color="tab:green", alpha=0.15)
    ax.set_title(f"cross-correlation of the residual of {output} with {inp}", fontsize=8)
    ax.set_xlabel("lag [samples]")
    lim = data_limits(list(vals), include=[-band, band], pad=0.2)
    if lim:
        ax.set_ylim(*lim)
    ax.grid(True, alpha=0.3)


def plot_nominal(nominal: Any, run: Any, references: Sequence[str], units: Mapping[str, str]) -> Any:
    """Nominal closed loop: tracked quantities and references, tracking errors, inputs (with limits, transient).

    Parameters
    ----------
    nominal : SimulationResult
        The run.
    run : Run
        Its definition (constraints, transient).
    references : sequence of str
        Recorded reference signals.
    units : mapping
        ``name -> unit`` (:func:`idkit.reporting.units.run_units`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    errs = [n for n in nominal.metrics.get("tracking_rmse", {}) if n in nominal.signals]
    limits = {c["name"]: c["limit"] for c in nominal.metrics.get("constraints", [])}
    cols, arrays = nominal.columns()
    table = dict(zip(cols, arrays))
    refs = [n for n in references if n in table]
    ref_units = {units.get(n) for n in refs}
    tracked = [n for n in nominal.output_names if units.get(n) in ref_units] or nominal.state_names[:1]
    transient = float(nominal.metrics.get("transient_s") or 0.0) or None
    rows = 1 + bool(errs) + bool(nominal.input_names)
    fig = new_figure(9.5, 1.0 + 2.3 * rows)
    axes = list(fig.subplots(rows, 1, squeeze=False, sharex=True)[:, 0])
    t = nominal.time
    unit = units.get(tracked[0])
    draw_time_panel(axes[0], [(n, t, table[n]) for n in tracked], unit=unit, ylabel=", ".join(tracked),
                    limits=limits, transient=transient,
                    dashed=[(f"{n} (reference)", t, table[n]) for n in refs])
    k = 1
    if errs:
        draw_time_panel(axes[k], [(n, t, table[n]) for n in errs], unit=units.get(errs[0]),
                        ylabel="tracking error " + ", ".join(errs), transient=transient)
        k += 1
    if nominal.input_names:
        draw_time_panel(axes[k], [(n, t, table[n]) for n in nominal.input_names],
                        unit=units.get(nominal.input_names[0]), ylabel="input " + ", ".join(nominal.input_names),
                        limits=limits, transient=transient)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"Nominal closed loop {nominal.label}: {run.controller.name} on {run.plant.name}, "
                 f"{run.t_final:g} s at dt = {run.dt:g} s", fontsize=10)
    return fig


def _hist(ax: Any, x: np.ndarray, bound: float | None, what: str, unit: str | None, colour: str) -> None:
    """Histogram of ``x`` on an axis chosen from the data; ``bound`` drawn when near, else named."""
    x = x[np.isfinite(x)]
    uu = "" if unit in (None, "-") else f" {unit}"
    if x.size == 0:
        ax.text(0.5, 0.5, "no finite sample", transform=ax.transAxes, ha="center")
        return
    near = bound is not None and bound > 0 and (x.max() <= 0 or bound <= _FAR * x.max()) and bound >= x.min() / _FAR
    pos = bool(np.all(x > 0))
    span = x.max() / x.min() if pos else 0.0
    use_log = pos and span > 20
    inc = [bound] if near and bound is not None else []
    lim = data_limits(x, include=inc, log=use_log)
    if use_log and lim:
        from matplotlib.ticker import NullFormatter

        bins = np.geomspace(lim[0], lim[1], 30)
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())
    elif lim and lim[1] > lim[0]:
        bins = np.linspace(lim[0], lim[1], 30)
    else:
        bins = 20
    ax.hist(x, bins=bins, color=colour, alpha=0.8, label=f"{x.size} samples")
    if lim:
        ax.set_xlim(*lim)
        if x.max() - x.min() < 0.01 * (lim[1] - lim[0]):  # one bar: name the spread it hides
            ax.plot([], [], " ", label=f"all within [{x.min():.10g}, {x.max():.10g}]{uu}")
    if bound is not None:
        if near:
            ax.axvline(bound, color="tab:red", ls="--", label=f"bound {bound:g}{uu}")
        else:
            ratio = bound / x.max() if x.max() > 0 else math.inf
            ax.plot([], [], " ", label=f"bound {bound:g}{uu} is {ratio:.2g} x the worst sample (off scale)")
    ax.set_xlabel(label(what, unit) + (" (log scale)" if use_log else ""))
    ax.set_ylabel("samples")
    from matplotlib.ticker import MaxNLocator

    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(True, alpha=0.3)
    if not use_log:
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4), useOffset=False)
    ax.legend(fontsize=7, loc="best")


def plot_mc_histograms(mc_metrics: Mapping[str, Any], summary: Mapping[str, Any] | None,
                       units: Mapping[str, str], kind: str) -> Any:
    """Histograms of Monte Carlo metrics: ``kind`` "tracking" (max |e| after the transient, RMSE) or "constraints".

    Parameters
    ----------
    mc_metrics : mapping
        Per-sample metrics (:func:`idkit.simulation.runner.simulate_samples` layout).
    summary : mapping, optional
        :func:`idkit.simulation.montecarlo.summarize` output (bounds).
    units : mapping
        ``name -> unit``.
    kind : {"tracking", "constraints"}
        Which figure.

    Returns
    -------
    matplotlib.figure.Figure or None
        None when there is nothing to draw.
    """
    fin = np.asarray(mc_metrics["finite"], dtype=bool)
    s = summary or {}
    if kind == "tracking":
        names = list(mc_metrics.get("tracking_rmse", {}))
        if not names:
            return None
        fig = new_figure(10.0, 1.0 + 2.8 * len(names))
        axes = fig.subplots(len(names), 2, squeeze=False)
        for i, n in enumerate(names):
            for j, (src, key, lab) in enumerate((("tracking_max_after_transient", "tracking",
                                                  f"max |{n}| after the transient"), ("tracking_rmse", "rmse",
                                                                                      f"RMSE of {n}"))):
                b = s.get(key, {}).get(n)
                _hist(axes[i, j], np.asarray(mc_metrics[src][n], float)[fin], b["bound"] if b else None, lab,
                      units.get(n), "C0")
        fig.suptitle(f"Monte Carlo tracking: {fin.size} samples ({int(np.sum(~fin))} non-finite, not shown)",
                     fontsize=10)
        return fig
    items = [(n, np.asarray(mc_metrics["constraint_max"][n], float), float(lim), n)
             for n, lim in mc_metrics.get("limits", {}).items()]
    items += [(n, np.asarray(mc_metrics["state_max_abs"][n], float), float(b["bound"]), n)
              for n, b in s.get("state_bounds", {}).items()]
    if not items:
        return None
    fig = new_figure(max(7.0, 4.3 * len(items)), 4.0)
    axes = fig.subplots(1, len(items), squeeze=False)[0]
    for ax, (n, x, lim, sig) in zip(axes, items):
        _hist(ax, x[fin], lim, f"max |{n}|", units.get(sig), "C2")
    fig.suptitle(f"Monte Carlo constraints ({fin.size} samples):\nlargest value per sample against its limit",
                 fontsize=10)
    return fig


def samples_meeting_bounds(mc_metrics: Mapping[str, Any], summary: Mapping[str, Any] | None) -> np.ndarray:
    """Boolean per sample: finite and every tracking, RMSE, constraint and state bound met.

    Parameters
    ----------
    mc_metrics : mapping
        Per-sample metrics.
    summary : mapping, optional
        Bounds (:func:`idkit.simulation.montecarlo.summarize`).
    """
    ok = np.asarray(mc_metrics["finite"], dtype=bool).copy()
    s = summary or {}
    with np.errstate(invalid="ignore"):
        for key, src in (("tracking", "tracking_max_after_transient"), ("rmse", "tracking_rmse")):
            for n, b in s.get(key, {}).items():
                ok &= np.asarray(mc_metrics[src][n], float) <= b["bound"]
        for n, lim in mc_metrics.get("limits", {}).items():
            ok &= np.asarray(mc_metrics["constraint_max"][n], float) <= lim
        for n, b in s.get("state_bounds", {}).items():
            ok &= np.asarray(mc_metrics["state_max_abs"][n], float) <= b["bound"]
    return ok


def plot_mc_gains(samples: Any, ok: np.ndarray, gain_box: Mapping[str, Sequence[float]] | None,
                  units: Mapping[str, str], design: Mapping[str, float] | None = None) -> Any:
    """Sampled gains (or the first two parameters) marked by whether every bound was met, with the certified box.

    Parameters
    ----------
    samples : Samples
        The drawn samples (``gains`` and ``params``).
    ok : ndarray of bool
        Per sample: every bound met (:func:`samples_meeting_bounds`).
    gain_box : mapping, optional
        The certified box ``gain -> (lo, hi)`` (drawn as a rectangle).
    units : mapping
        ``name -> unit``.
    design : mapping, optional
        The design values (drawn as a star), e.g. the paper's gains.

    Returns
    -------
    matplotlib.figure.Figure or None
        None with fewer than two sampled quantities.
    """
    from matplotlib.patches import Rectangle

    src = samples.gains if len(samples.gains) >= 2 else samples.params
    names = list(src)[:2]
    if len(names) < 2:
        return None
    xs, ys = np.asarray(src[names[0]], float), np.asarray(src[names[1]], float)
    fig = new_figure(8.5, 5.0)
    ax = fig.add_subplot(111)
    ax.scatter(xs[ok], ys[ok], s=12, c="C0", label=f"every bound met ({int(ok.sum())})")
    ax.scatter(xs[~ok], ys[~ok], s=18, c="tab:red", marker="x", label=f"some bound missed ({int((~ok).sum())})")
    box = dict(gain_box or {})
    inc_x: list[float] = []
    inc_y: list[float] = []
    if src is samples.gains and names[0] in box and names[1] in box:
        (la, ha), (lb, hb) = box[names[0]], box[names[1]]
        ax.add_patch(Rectangle((la, lb), ha - la, hb - lb, fill=False, ec="tab:blue", lw=1.8,
                               label=f"certified box {names[0]} [{la:.4g}, {ha:.4g}], {names[1]} [{lb:.4g}, {hb:.4g}]"))
        inc_x, inc_y = [la, ha], [lb, hb]
    if design and names[0] in design and names[1] in design:
        dx, dy = float(design[names[0]]), float(design[names[1]])
        ax.plot([dx], [dy], "*", color="tab:orange", ms=13, mec="k",
                label=f"design gains ({names[0]} = {dx:.4g}, {names[1]} = {dy:.4g})")
        inc_x, inc_y = inc_x + [dx], inc_y + [dy]
    for axis, vals, inc, setter, scale in ((names[0], xs, inc_x, ax.set_xlim, ax.set_xscale),
                                           (names[1], ys, inc_y, ax.set_ylim, ax.set_yscale)):
        allv = np.concatenate([vals, np.asarray(inc, float)])
        use_log = bool(np.all(allv > 0)) and allv.max() / allv.min() > 20
        lim = data_limits(vals, include=inc, log=use_log)
        if use_log:
            scale("log")
        if lim:
            setter(*lim)
    ax.set_xlabel(label(names[0], units.get(names[0])) + (" (log scale)" if ax.get_xscale() == "log" else ""))
    ax.set_ylabel(label(names[1], units.get(names[1])) + (" (log scale)" if ax.get_yscale() == "log" else ""))
    ax.grid(True, which="both", alpha=0.25)
    legend_outside(ax)
    if src is not samples.gains:
        what = "plant parameter samples"
    elif box:
        what = "gains drawn uniformly from the certified box"
    else:
        what = "gain samples (no certified box given)"
    ax.set_title(f"Monte Carlo samples: {what} ({len(xs)} samples)", fontsize=10)
    return fig
