"""Plots of an identification result: measured against simulated outputs, and the residual analysis.

Drawn with :class:`matplotlib.figure.Figure` objects (never pyplot: the
caller's backend is left alone) and written atomically as PNG files.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from idkit.identification.openloop import OpenLoop
from idkit.jsonio import file_mode
from idkit.model import Model

__all__ = ["plot_fit"]


def _save(fig: Any, path: Path) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".png", dir=path.parent)
    os.fchmod(fd, file_mode())  # 0644 with the usual umask, like the JSON (mkstemp makes 0600)
    os.close(fd)
    try:
        fig.savefig(tmp, format="png", dpi=90)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def plot_fit(model: Model, datasets: Sequence[Any], result: Any, out_dir: str | Path) -> list[Path]:
    """Write ``compare_<k>.png`` and ``residuals_<k>.png`` for each log ``k`` (1-based).

    Parameters
    ----------
    model : Model
        The identified plant.
    datasets : sequence of Dataset
        The logs of the fit, in order.
    result : IdentificationResult
        The fit (parameters, initial states, residual analysis).
    out_dir : str or Path
        Folder (created when missing).

    Returns
    -------
    list of Path
        Files written.
    """
    from matplotlib.figure import Figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    subs = result.info.get("substeps_per_log", [result.info.get("substeps", 1)] * len(datasets))
    for k, d in enumerate(datasets):
        row = result.initial_states[k]
        x0 = np.array([row["states"][s]["value"] for s in model.state_names])
        Y = OpenLoop(model, d.time, d.inputs, d.hold, int(subs[k])).outputs(result.values, x0)
        names = [n for n in model.output_names if n in d.outputs]
        ana = result.residuals.get("datasets", [{}] * len(datasets))[k].get("outputs", {})
        fig = Figure(figsize=(8, 2.4 * len(names)))
        axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
        for ax, n in zip(axes, names):
            j = model.output_names.index(n)
            fitp = ana.get(n, {}).get("fit_percent", float("nan"))
            ax.plot(d.time, d.outputs[n], lw=0.7, label=f"{n} measured")
            ax.plot(d.time, Y[:, j], lw=0.8, ls="--", label=f"{n} simulated (fit {fitp:.1f} %)")
            ax.legend(loc="upper right", fontsize=7)
        axes[-1].set_xlabel("t [s]")
        fig.suptitle(f"{model.name}: {d.path}", fontsize=9)
        fig.tight_layout()
        p = out / f"compare_{k + 1}.png"
        _save(fig, p)
        files.append(p)
        ncol = 2 + max(1, len(model.input_names))
        fig = Figure(figsize=(3.2 * ncol, 2.4 * len(names)))
        axes = fig.subplots(len(names), ncol, squeeze=False)
        for i, n in enumerate(names):
            j = model.output_names.index(n)
            e = d.outputs[n] - Y[:, j]
            axes[i, 0].plot(d.time, e, lw=0.5)
            axes[i, 0].set_title(f"residual {n}", fontsize=8)
            a = ana.get(n)
            if a:
                ac = a["autocorrelation"]
                axes[i, 1].stem(ac["lags"], ac["values"], basefmt=" ")
                for sgn in (1, -1):
                    axes[i, 1].axhline(sgn * ac["bound99"], color="r", ls=":", lw=0.8)
                w = a["whiteness"]
                axes[i, 1].set_title(f"autocorrelation (Ljung-Box p = {w['p_value']:.2g})", fontsize=8)
                for c, un in enumerate(model.input_names):
                    xc = a["cross_correlation"][un]
                    axes[i, 2 + c].stem(xc["lags"], xc["values"], basefmt=" ")
                    for sgn in (1, -1):
                        axes[i, 2 + c].axhline(sgn * xc["bound99"], color="r", ls=":", lw=0.8)
                    axes[i, 2 + c].set_title(f"cross-correlation with {un}", fontsize=8)
        fig.tight_layout()
        p = out / f"residuals_{k + 1}.png"
        _save(fig, p)
        files.append(p)
    return files
