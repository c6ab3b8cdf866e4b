"""Plots of an identification result written by the CLI: measured against simulated outputs, the residual analysis.

The figures are those of the pipeline's report (:mod:`idkit.reporting.study_plots`: axis labels
with units, legends outside the data, each error on an axis of its own), drawn on bare
:class:`matplotlib.figure.Figure` objects (never pyplot: the caller's backend is left alone) and
written atomically as PNG files.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from idkit.identification.openloop import OpenLoop
from idkit.jsonio import check_not_an_input, replaced_atomically
from idkit.model import Model

__all__ = ["plot_fit", "plot_prediction", "check_plot_targets"]


def _save(fig: Any, path: Path) -> Path:
    # a locked temporary beside the file, renamed onto it; those of killed runs are removed (issue 21)
    with replaced_atomically(path, ".png") as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    return path


def check_plot_targets(out_dir: str | Path, n_logs: int, inputs: Sequence[Any]) -> None:
    """Refuse a ``--plots`` folder where a figure (``compare_<k>.png``, ``residuals_<k>.png``) would replace an input.

    Parameters
    ----------
    out_dir : str or Path
        The plots folder.
    n_logs : int
        Number of logs (one pair of figures each).
    inputs : sequence
        Every file the command reads (logs, plant file, ``--out``); None entries are skipped.

    Raises
    ------
    OutputError
        A figure's path is one of the inputs (issue 21: ``--data DIR/compare_1.png`` was overwritten).
    """
    out = Path(out_dir)
    for k in range(n_logs):
        for name in (f"compare_{k + 1}.png", f"residuals_{k + 1}.png"):
            check_not_an_input(out / name, inputs, directory=False, option="--plots")


def plot_fit(model: Model, datasets: Sequence[Any], result: Any, out_dir: str | Path) -> list[Path]:
    """Write ``compare_<k>.png`` and ``residuals_<k>.png`` for each log ``k`` (1-based).

    ``compare``: each measured output against the model simulated with the estimates, the error on
    an axis of its own below it; ``residuals``: the residuals, their autocorrelation and their
    cross-correlation with each input, with the 99 % bands of white noise.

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
    from idkit.reporting.study_plots import plot_fit as draw_fit
    from idkit.reporting.study_plots import plot_residuals
    from idkit.reporting.units import model_units

    out = Path(out_dir)
    check_plot_targets(out, len(datasets), [d.path for d in datasets])
    out.mkdir(parents=True, exist_ok=True)
    units = model_units(model)
    noise = result.info.get("noise_std") if isinstance(result.info.get("noise_std"), dict) else None
    files: list[Path] = []
    subs = result.info.get("substeps_per_log", [result.info.get("substeps", 1)] * len(datasets))
    for k, d in enumerate(datasets):
        row = result.initial_states[k]
        x0 = np.array([row["states"][s]["value"] for s in model.state_names])
        Y = OpenLoop(model, d.time, d.inputs, d.hold, int(subs[k])).outputs(result.values, x0)
        measured, simulated = _outputs(model, d, Y)
        ana = result.residuals.get("datasets", [{}] * len(datasets))[k].get("outputs", {})
        fits = {n: ana[n]["fit_percent"] for n in measured if "fit_percent" in (ana.get(n) or {})}
        fig = draw_fit(np.asarray(d.time, float), measured, simulated, units=units, noise_std=noise, errors=True,
                       title=f"{model.name}: {d.path}: measured and simulated with the estimates"
                             + (" (fit " + ", ".join(f"{n} {v:.1f} %" for n, v in fits.items()) + ")" if fits else ""))
        files.append(_save(fig, out / f"compare_{k + 1}.png"))
        fig = plot_residuals(np.asarray(d.time, float), measured, simulated, units=units, analysis=ana, cross=True,
                             title=f"{model.name}: {d.path}: residuals, their autocorrelation and cross-correlations")
        files.append(_save(fig, out / f"residuals_{k + 1}.png"))
    return files


def _outputs(model: Model, d: Any, Y: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``{output: measured}``, ``{output: simulated}`` of the outputs the log measures."""
    names = [n for n in model.output_names if n in d.outputs]
    n = Y.shape[0]
    return ({k: np.asarray(d.outputs[k], float)[:n] for k in names},
            {k: Y[:, model.output_names.index(k)] for k in names})


def plot_prediction(png: str | Path, model: Model, d: Any, Y: np.ndarray, nrmse: dict[str, float] | None = None
                    ) -> Path:
    """Write ``idkit predict``'s PNG: measured against predicted per output, the error on its own axis.

    Parameters
    ----------
    png : str or Path
        The file (written atomically).
    model : Model
        The plant.
    d : Dataset
        The log.
    Y : ndarray
        Predicted outputs, one column per model output.
    nrmse : dict, optional
        NRMSE [%] per output, named in the legend.

    Returns
    -------
    Path
        The file written.
    """
    from idkit.reporting.study_plots import plot_fit as draw_fit
    from idkit.reporting.units import model_units

    measured, predicted = _outputs(model, d, Y)
    fig = draw_fit(np.asarray(d.time, float)[: Y.shape[0]], measured, predicted, units=model_units(model),
                   nrmse=nrmse, errors=True, title=f"{model.name}: prediction on {d.path}")
    return _save(fig, Path(png))
