"""``idkit compare LOG RESULT.json [RESULT2.json ...]``: several identified models on one log (MATLAB's ``compare``).

Each result is simulated on the log (its parameters held, the initial state
fitted to the log's first samples unless ``--no-fit-x0``, at least the
substeps its fit used) and the fit per output is printed:
``fit % = 100 (1 - |y - y_sim| / |y - mean y|)``, with the RMSE and NRMSE.
The model of each result is its recorded model (built with the build
options it records), or ``--model`` for all (a plant file, say).  With
``--out compare.json`` the figures are written there and a plot
``compare.png`` beside it: per output, the measured signal and every
model's simulation, and their errors on an axis of their own.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from idkit.cli.identify import _dataset, _model, _Parser, _read_params, parse_options, write_atomic
from idkit.cli.logargs import add_log_arguments, preprocessing_record, read_preprocessed
from idkit.errors import DataError, DesignError
from idkit.identification.logs import parse_mapping
from idkit.identification.prediction import fit_figures, simulate_log
from idkit.jsonio import check_output_file, read_json, to_jsonable
from idkit.text import printable

__all__ = ["main", "compare_results"]


def _parser() -> _Parser:
    ap = _Parser(prog="idkit compare", formatter_class=argparse.RawDescriptionHelpFormatter,
                 description="Simulate one or more identification results on a log and compare their fit per\n"
                             "output (fit %, RMSE, NRMSE), like MATLAB's compare(z, m1, m2); with --out also\n"
                             "write the figures as JSON and a plot .png beside it.",
                 epilog="example:\n  idkit compare data/piezo_validation.csv r_foh.json r_bandlimited.json\n"
                        "  idkit compare --out cmp.json val.csv result1.json result2.json")
    ap.add_argument("log", metavar="LOG.csv", help="the log to compare on (required)")
    ap.add_argument("results", nargs="+", metavar="RESULT.json", help="identification results (required)")
    ap.add_argument("--model", default=None,
                    help="model of every result: name, plug-in or plant file (default: each result's recorded "
                         "model and build options)")
    ap.add_argument("--option", action="append", default=None, metavar="key=value",
                    help="model build option, with --model (default: those each result records)")
    add_log_arguments(ap)
    ap.add_argument("--no-fit-x0", action="store_true",
                    help="start every model from its initial state (default: fitted to the log)")
    ap.add_argument("--out", default=None, metavar="COMPARE.json",
                    help="write the figures here and the plot as .png beside it (default: printed only)")
    return ap


def _result_model(a: argparse.Namespace, path: str) -> Any:
    """The model a result is simulated with."""
    if a.model is not None:
        opts = parse_options(a.option) if a.option is not None else _recorded(path)
        return _model(a.model, opts)
    doc = read_json(path, what="result file")
    name = doc.get("model") if isinstance(doc, dict) else None
    if not isinstance(name, str):
        raise DataError("no 'model' name (not an idkit identify result)", file=path, key="model")
    return _model(name, _recorded(path))


def _recorded(path: str) -> dict[str, Any]:
    doc = read_json(path, what="result file")
    info = doc.get("info") if isinstance(doc, dict) else None
    opts = info.get("options") if isinstance(info, dict) else None
    return dict(opts) if isinstance(opts, dict) else {}


def compare_results(a: argparse.Namespace) -> list[dict[str, Any]]:
    """Per result: its figures on the log and the series to plot.

    Parameters
    ----------
    a : Namespace
        Parsed ``idkit compare`` options.
    """
    log = read_preprocessed(a.log, a)
    mapping = parse_mapping(a.map)
    rows = []
    for path in a.results:
        model = _result_model(a, path)
        vals, doc = _read_params(path, model)
        p = model.parameters.vector(vals)
        data = _dataset(a.model or model.name, model, log, mapping, a.hold)
        sim = simulate_log(model, data, p, info=doc.get("info"), fit_x0=not a.no_fit_x0)
        rows.append({"result": path, "model": model.name, "hold": data.hold, "substeps": sim.substeps,
                     "x0": sim.x0.tolist(), **fit_figures(model, data, sim.outputs),
                     "_series": (data, model, sim.outputs)})
    return rows


def _plot(png: str, rows: Sequence[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from idkit.reporting.units import model_units

    data0, model0, _ = rows[0]["_series"]
    names = [n for n in model0.output_names if n in data0.outputs]
    units = model_units(model0)
    fig, axes = plt.subplots(2 * len(names), 1, figsize=(9, 3.2 * len(names)), sharex=True, squeeze=False,
                             gridspec_kw={"height_ratios": [3, 1.4] * len(names)})
    for i, n in enumerate(names):
        ax, ax_e = axes[2 * i, 0], axes[2 * i + 1, 0]
        un = f" [{units[n]}]" if units.get(n) not in (None, "", "-") else ""
        ax.plot(data0.time, data0.outputs[n], color="k", lw=0.9, label=f"{n} measured")
        for r in rows:
            d, m, Y = r["_series"]
            if n not in m.output_names:
                continue
            j = m.output_names.index(n)
            label = f"{Path(r['result']).name}: fit {r['fit_percent'].get(n, float('nan')):.1f} %"
            ax.plot(d.time, Y[:, j], lw=0.8, ls="--", label=label)
            ax_e.plot(d.time, np.asarray(d.outputs[n]) - Y[:, j], lw=0.6, label=Path(r["result"]).name)
        ax.set_ylabel(f"{n}{un}")
        ax_e.set_ylabel(f"error{un}")
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
        ax.set_title(f"{n}: measured and simulated by each result", fontsize=9)
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    write_atomic(png, lambda tmp: fig.savefig(tmp, format="png", dpi=90), binary="path")
    plt.close(fig)


def main(argv: Sequence[str]) -> int:
    """``idkit compare``: fit % of each result on a log, printed; JSON and plot with ``--out``."""
    a = _parser().parse_args(list(argv))
    png = None
    if a.out is not None:
        if Path(a.out).suffix.lower() != ".json":
            raise DesignError(f"--out {a.out!r}: compare writes JSON (and a .png beside it)", key="--out")
        png = str(Path(a.out).with_suffix(".png"))
        for f in (a.out, png):
            check_output_file(f, inputs=[a.log, *a.results, a.model if a.model and a.model.endswith(".py") else None])
    rows = compare_results(a)
    for r in rows:
        for n, v in r["fit_percent"].items():
            print(f"compare {printable(r['result'])} ({r['model']}): {n} fit {v:.2f} %, rmse {r['rmse'][n]:.4g}, "
                  f"nrmse {r['nrmse_percent'][n]:.3g} %")
    if a.out is not None:
        _plot(png, rows)
        doc = {"log": a.log, "preprocessing": preprocessing_record(a), "plot": png,
               "results": [{k: v for k, v in r.items() if k != "_series"} for r in rows]}
        write_atomic(a.out, lambda fh: json.dump(to_jsonable(doc), fh, indent=2, allow_nan=False))
        print(f"wrote {a.out} and {png}")
    else:
        print("figures not written (give --out compare.json)", file=sys.stderr)
    return 0
