"""Shared drawing rules of idkit's figures (bare matplotlib Figures, no pyplot state).

Every figure is made by :func:`new_figure` (constrained layout, so labels and
legends placed outside the axes are not clipped), gets its legend from
:func:`legend_outside` (to the right of the axes, never over the data), its
axis ranges from the data (:func:`data_limits`, so values near 1e-10 are not
drawn on a 0-to-bound axis), and is written by :func:`save_png` (temporary
file, then rename).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

__all__ = ["new_figure", "legend_outside", "save_png", "data_limits", "true_intervals", "group_by_unit"]


def new_figure(width: float, height: float) -> Any:
    """A bare :class:`matplotlib.figure.Figure` with constrained layout (nothing clipped, no pyplot).

    Parameters
    ----------
    width, height : float
        Size in inches.
    """
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def legend_outside(ax: Any, fontsize: float = 8, **kw: Any) -> Any:
    """Legend to the right of ``ax`` (outside the data area); none when nothing is labelled.

    Parameters
    ----------
    ax : matplotlib Axes
        The axes.
    fontsize : float
        Font size of the entries.
    **kw
        Passed to ``Axes.legend``.
    """
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return None
    return ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                     fontsize=fontsize, **kw)


def save_png(fig: Any, path: str | Path, dpi: int = 110) -> Path:
    """Write ``fig`` as PNG to ``path`` atomically (``<name>.tmp.png`` then rename).

    Parameters
    ----------
    fig : matplotlib Figure
        The figure.
    path : path
        Target file (its folder is created).
    dpi : int
        Resolution.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.stem + ".tmp.png")
    fig.savefig(tmp, dpi=dpi)
    tmp.replace(p)
    return p


def data_limits(values: Iterable[float], include: Sequence[float] = (), pad: float = 0.08,
                log: bool = False) -> tuple[float, float] | None:
    """Axis range from the finite data (and the values in ``include``), padded; None without data.

    A constant sample gets a range of +-10 % of its magnitude (or +-1 at 0),
    so tiny values are never drawn as a blank axis.  With ``log`` only
    positive values count and the padding is multiplicative.

    Parameters
    ----------
    values : iterable of float
        The data.
    include : sequence of float
        Values that must be in the range (e.g. a bound near the data).
    pad : float
        Padding as a fraction of the span (of log10 of it with ``log``).
    log : bool
        Range for a logarithmic axis.
    """
    x = np.asarray(list(values) + list(include), dtype=float).ravel()
    x = x[np.isfinite(x)]
    if log:
        x = x[x > 0]
    if x.size == 0:
        return None
    lo, hi = float(np.min(x)), float(np.max(x))
    if log:
        a, b = math.log10(lo), math.log10(hi)
        w = b - a if b > a else 0.5
        return 10 ** (a - pad * w), 10 ** (b + pad * w)
    if hi == lo:
        d = 0.1 * abs(lo) if lo != 0 else 1.0
        return lo - d, hi + d
    w = hi - lo
    return lo - pad * w, hi + pad * w


def true_intervals(mask: np.ndarray, t: np.ndarray) -> list[tuple[float, float]]:
    """Time intervals ``(t_start, t_end)`` over which the boolean ``mask`` holds."""
    m = np.asarray(mask, dtype=bool)
    if m.size == 0 or not m.any():
        return []
    d = np.diff(m.astype(int))
    starts = list(np.nonzero(d == 1)[0] + 1)
    ends = list(np.nonzero(d == -1)[0])
    if m[0]:
        starts.insert(0, 0)
    if m[-1]:
        ends.append(m.size - 1)
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends)]


def group_by_unit(names: Sequence[str], units: dict[str, str], scale: dict[str, float] | None = None,
                  max_per_panel: int = 4, max_ratio: float = 100.0) -> list[tuple[str | None, list[str]]]:
    """Split ``names`` into panels: one unit per panel, at most ``max_per_panel`` curves, similar magnitudes.

    Within a unit the names are ordered by their magnitude ``scale[name]`` and
    a new panel starts when the largest magnitude would exceed ``max_ratio``
    times the smallest (so a small signal is not flattened by a big one of
    the same unit).  Every name appears in exactly one panel, panels keep the
    declaration order of their names.

    Parameters
    ----------
    names : sequence of str
        Curves to place, in declaration order.
    units : dict
        ``name -> unit`` (names without one are grouped under None).
    scale : dict, optional
        ``name -> typical magnitude`` (e.g. max |x|).
    max_per_panel : int
        Largest number of curves in one panel.
    max_ratio : float
        Largest magnitude ratio inside one panel.

    Returns
    -------
    list of (unit, names)
        Panels in the order of the first name of each unit.
    """
    order: list[str | None] = []
    by_unit: dict[str | None, list[str]] = {}
    for n in names:
        u = units.get(n)
        if u not in by_unit:
            by_unit[u] = []
            order.append(u)
        by_unit[u].append(n)
    panels: list[tuple[str | None, list[str]]] = []
    for u in order:
        members = by_unit[u]
        if scale:
            members = sorted(members, key=lambda n: (scale.get(n, 0.0) or 0.0))
        cur: list[str] = []
        lo = None
        for n in members:
            s = abs(scale.get(n, 0.0) or 0.0) if scale else 0.0
            if cur and (len(cur) >= max_per_panel or (scale and lo is not None and lo > 0 and s > max_ratio * lo)
                        or (scale and lo == 0 and s > 0)):
                panels.append((u, cur))
                cur, lo = [], None
            cur.append(n)
            lo = s if lo is None else lo
        if cur:
            panels.append((u, cur))
    rank = {n: i for i, n in enumerate(names)}
    return [(u, sorted(g, key=lambda n: rank[n])) for u, g in panels]  # declaration order inside a panel
