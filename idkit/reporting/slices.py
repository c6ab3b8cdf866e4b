"""2-D slices of a certification problem's feasible gain set (``idkit certify --plots``).

Each slice varies two of the box gains with every other value at the design
point, evaluates every condition's margin in floating point on a grid, and
colours each cell by the conditions that fail there (green where all hold),
so the binding condition of each part of the infeasible region is named in
the legend.  Axis rules: a gain whose box (or design value) is positive is
drawn on a logarithmic axis from a third of its lower end to three times its
upper end (no half-plot of negative gains, decades readable); a gain that can
be zero or negative on a linear axis over its box widened by its width on each
side.  The title names the two gains and the fixed values of the other box
gains; the other fixed values the conditions read are listed under the axes.
The float shading is a picture, not the certificate: the certified box (blue
rectangle) is the proof, made in interval arithmetic by
:func:`idkit.certification.certify.certify`.
"""
from __future__ import annotations

import math
import textwrap
from fractions import Fraction
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from idkit.reporting.style import new_figure, save_png
from idkit.reporting.units import label

__all__ = ["plot_gain_slices", "slice_axis", "failing_sets"]

_FAIL_COLOURS = ("#e6550d", "#756bb1", "#d62728", "#8c564b", "#e377c2", "#7f7f7f")
_MAX_FAIL_CLASSES = 5


def _float(v: Any) -> float:
    return float(Fraction(v)) if isinstance(v, str) else float(v)


def slice_axis(point: float, box: Sequence[float] | None, n: int) -> tuple[np.ndarray, bool]:
    """Grid of one gain of a slice and whether its axis is logarithmic.

    Parameters
    ----------
    point : float
        Design value of the gain.
    box : (lo, hi) or None
        Its certified interval.
    n : int
        Grid points.

    Returns
    -------
    (ndarray, bool)
        The grid, and True for a logarithmic axis (positive gains).
    """
    lo, hi = (float(box[0]), float(box[1])) if box is not None else (point, point)
    if lo > 0 and hi > 0:
        if box is None:
            return np.geomspace(lo / 10.0, hi * 10.0, n), True
        return np.geomspace(lo / 3.0, hi * 3.0, n), True
    if box is None:
        d = 0.5 * abs(point) if point else 1.0
        return np.linspace(point - d, point + d, n), False
    w = max(hi - lo, 1e-12)
    return np.linspace(lo - w, hi + w, n), False


def failing_sets(problem: Any, values: Mapping[str, float]) -> tuple[float, tuple[str, ...]]:
    """Smallest float margin of the conditions at ``values`` and the ids of those that fail there.

    A condition whose margin cannot be evaluated (division by zero, a
    square root of a negative number) counts as failing.

    Parameters
    ----------
    problem : CertificationProblem
        Its conditions.
    values : mapping
        Gains and parameters.
    """
    from idkit.certification.conditions import FLOAT

    worst = math.inf
    failing: list[str] = []
    for c in problem.conditions:
        try:
            m = float(c.margin(values, FLOAT))
        except (ZeroDivisionError, ValueError, OverflowError):
            m = -math.inf
        if not math.isfinite(m) and m > 0:
            m = math.inf
        ok = m > 0 if c.strict else m >= 0
        if not ok or math.isnan(m):
            failing.append(c.id)
        worst = min(worst, m) if not math.isnan(m) else -math.inf
    return worst, tuple(failing)


def plot_gain_slices(problem: Any, box: Mapping[str, Sequence[float]] | None, out_dir: str | Path,
                     *, n_grid: int = 120, max_pairs: int = 6, units: Mapping[str, str] | None = None) -> list[str]:
    """Write one PNG per pair of box gains: feasible set, failing conditions, design point and certified box.

    Parameters
    ----------
    problem : CertificationProblem
        Its conditions, design point and ``box_gains`` (pairs in that order).
    box : mapping or None
        The certified box ``gain -> (lo, hi)`` (drawn as a rectangle), or None.
    out_dir : path
        Directory for the PNG files (created if missing).
    n_grid : int
        Grid points per axis.
    max_pairs : int
        At most this many pairs are drawn.
    units : mapping, optional
        ``gain -> unit`` for the axis labels (e.g. :func:`idkit.reporting.units.model_units` of the controller).

    Returns
    -------
    list of str
        The PNG paths written (``<design>_slice_<a>_<b>.png``).
    """
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch, Rectangle

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    gains = list(problem.box_gains)
    pt = {k: _float(v) for k, v in problem.point.items()}
    pairs = [(a, b) for i, a in enumerate(gains) for b in gains[i + 1:]][:max_pairs]
    read = sorted({v for c in problem.conditions for v in c.variables} - set(gains))
    files: list[str] = []
    for a, b in pairs:
        xa, log_a = slice_axis(pt[a], box.get(a) if box else None, n_grid)
        xb, log_b = slice_axis(pt[b], box.get(b) if box else None, n_grid)
        worst = np.full((n_grid, n_grid), np.nan)
        sets: list[list[tuple[str, ...]]] = []
        for i, vb in enumerate(xb):
            row = []
            for j, va in enumerate(xa):
                v = dict(pt)
                v[a], v[b] = float(va), float(vb)
                worst[i, j], fail = failing_sets(problem, v)
                row.append(fail)
            sets.append(row)
        # classes: 0 feasible, 1.. the most frequent failing sets, last "other combinations"
        counts: dict[tuple[str, ...], int] = {}
        for row in sets:
            for f in row:
                if f:
                    counts[f] = counts.get(f, 0) + 1
        ranked = sorted(counts, key=lambda f: -counts[f])
        named = ranked[:_MAX_FAIL_CLASSES]
        other = len(ranked) > len(named)
        cls = np.zeros((n_grid, n_grid))
        for i, row in enumerate(sets):
            for j, f in enumerate(row):
                cls[i, j] = 0 if not f else (named.index(f) + 1 if f in named else len(named) + 1)
        colours = ["#a1d99b"] + [_FAIL_COLOURS[k % len(_FAIL_COLOURS)] for k in range(len(named))]
        if other:
            colours.append("#bdbdbd")
        fig = new_figure(8.6, 5.4)
        ax = fig.add_subplot(111)
        ax.pcolormesh(xa, xb, cls, cmap=ListedColormap(colours), vmin=-0.5, vmax=len(colours) - 0.5,
                      shading="nearest", alpha=0.55)
        finite = np.where(np.isfinite(worst), worst, -1.0)
        if np.any(finite > 0) and np.any(finite <= 0):
            ax.contour(xa, xb, (finite > 0).astype(float), levels=[0.5], colors="k", linewidths=0.9)
        handles: list[Any] = []
        if np.any(cls == 0):
            handles.append(Patch(color=colours[0], alpha=0.55,
                                 label=f"feasible: all {len(problem.conditions)} conditions hold (float)"))
        for k, f in enumerate(named):
            ids = ", ".join(f)
            handles.append(Patch(color=colours[k + 1], alpha=0.55,
                                 label=f"infeasible: {ids} fail{'s' if len(f) == 1 else ''}"))
        if other:
            handles.append(Patch(color=colours[-1], alpha=0.55, label="infeasible: other combinations"))
        if box is not None and a in box and b in box:
            (la, ha), (lb, hb) = box[a], box[b]
            rect = Rectangle((la, lb), ha - la, hb - lb, fill=False, ec="tab:blue", lw=1.8,
                             label=f"certified box {a} [{la:.4g}, {ha:.4g}], {b} [{lb:.4g}, {hb:.4g}]")
            ax.add_patch(rect)
            handles.append(rect)
        (star,) = ax.plot([pt[a]], [pt[b]], "r*", ms=12, label=f"design point ({a} = {pt[a]:.4g}, {b} = {pt[b]:.4g})")
        handles.append(star)
        if log_a:
            ax.set_xscale("log")
        if log_b:
            ax.set_yscale("log")
        ax.set_xlim(float(xa[0]), float(xa[-1]))
        ax.set_ylim(float(xb[0]), float(xb[-1]))
        un = dict(units or {})
        ax.set_xlabel(label(a, un.get(a)) + (" (log scale)" if log_a else ""))
        ax.set_ylabel(label(b, un.get(b)) + (" (log scale)" if log_b else ""))
        others = [g for g in gains if g not in (a, b)]
        fixed = ", ".join(f"{g} = {pt[g]:.4g}" for g in others)
        where = "" if np.any(cls == 0) else " (no feasible point in this slice)"
        where = " (every point of this slice feasible)" if not named and not other else where
        ax.set_title(f"{problem.design}: slice {a}-{b}{where}"
                     + (f"\nfixed at the design point: {fixed}" if fixed else ""), fontsize=9)
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7.5, borderaxespad=0.0)
        if read:
            shown = [f"{n} = {pt[n]:.4g}" for n in read if n in pt]
            text = "other values read by the conditions, at the design point: " + ", ".join(shown[:10])
            if len(shown) > 10:
                text += f", ... ({len(shown) - 10} more)"
            fig.supxlabel(textwrap.fill(text, 150), fontsize=6.5)
        f = out / f"{problem.design}_slice_{a}_{b}.png"
        save_png(fig, f)
        files.append(str(f))
    return files

