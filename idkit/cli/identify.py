"""``idkit identify`` and ``idkit predict``.

``idkit identify --model NAME --data LOG.csv [--data LOG2.csv ...] [--map COLUMN=signal ...]
[--fix name=value ...] [--free name ...] [--start name=value ...] [--x0 STATE=value ...]
[--fix-x0 STATE ...] [--free-x0 STATE ...] [--no-fit-x0] [--hold zoh|foh|bandlimited]
[--method lm|multiple-shooting] [--starts N] [--workers N] [--noise OUTPUT=sigma ...]
[--plots DIR] [--option key=value ...] [--allow-unidentifiable] [--out result.json]`` (the result is
printed; ``result.json`` is written only with ``--out``)

Several ``--data`` logs are fitted together (shared parameters, one initial
state per log, columns may differ).  A fit that fails its acceptance checks
(stationarity, lack of fit, the model's declared constraints, finiteness) is
written with ``verdict.accepted: false`` and the reasons, and the command
exits with code 5 ("fit rejected", :class:`~idkit.errors.FitRejectedError`).

``idkit predict --model NAME --params result.json --data LOG.csv
[--out pred.json]`` simulates the identified model on another log (initial
state fitted, parameters held) and prints the RMSE per output; only with
``--out`` does it write the JSON and a plot ``<out>.png`` next to it.

``--option key=value`` passes build options to the model factory (e.g.
``--option input=u`` for ``piezo_boucwen`` driven by the logged voltage);
values are parsed as bool/int/float literals or kept as strings, never
evaluated.  Outputs are written atomically (temp file + rename); on bad input
(exit code 2) or an unidentifiable problem (exit code 3) nothing is written.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from idkit.identification.logs import parse_mapping, read_log
from idkit.errors import DataError, DesignError, FitRejectedError
from idkit.identification.estimator import METHODS, Dataset, identify, make_dataset, fit_initial_state
from idkit.identification.baseline import format_baseline, online_baseline
from idkit.identification.inputs import HOLDS
from idkit.jsonio import check_output_file, file_mode, to_jsonable

__all__ = ["identify_main", "predict_main", "parse_options", "write_atomic"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # pragma: no cover - argparse path
        from idkit.cli.main import usage_hint  # "did you mean" for a mistyped option or choice

        raise DataError(f"{self.prog}: {message}{usage_hint(self, message)}")


def parse_options(items: Sequence[str] | None) -> dict[str, Any]:
    """Parse ``key=value`` model build options without evaluating anything."""
    out: dict[str, Any] = {}
    for item in items or ():
        k, sep, v = item.partition("=")
        k, v = k.strip(), v.strip()
        if not sep or not k.isidentifier():
            raise DataError(f"--option {item!r}: expected key=value")
        low = v.lower()
        if low in ("true", "false"):
            out[k] = low == "true"
            continue
        if "_" in v or not v.isascii():  # int()/float() would read 1_0 as 10: keep such text a string
            out[k] = v
            continue
        try:
            out[k] = int(v)
            continue
        except ValueError:
            pass
        try:
            out[k] = float(v)
            continue
        except ValueError:
            out[k] = v
    return out


def _parse_values(items: Sequence[str] | None, what: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items or ():
        k, sep, v = item.partition("=")
        if not sep:
            raise DataError(f"{what} {item!r}: expected name=value")
        try:
            if "_" in v or not v.strip().isascii():  # float() would read 1_0 as 10 and non-ASCII digits
                raise ValueError(v)
            val = float(v)
        except ValueError:
            raise DataError(f"{what} {item!r}: {v!r} is not a number") from None
        if not math.isfinite(val):
            raise DataError(f"{what} {item!r}: value must be finite")
        out[k.strip()] = val
    return out


def write_atomic(path: str | Path, write: Any, binary: bool = False) -> None:
    """Write a file through a temporary file in the same folder, then rename.

    Parameters
    ----------
    path : str or Path
        Destination.
    write : callable
        ``write(fh)`` for text/bytes content, or ``write(tmp_path)`` when
        ``binary == "path"`` (e.g. matplotlib ``savefig``).
    binary : bool or "path"
        Open mode of the temporary file.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    check_output_file(path)
    folder.mkdir(parents=True, exist_ok=True)  # missing parents, as write_json_atomic
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=folder)
    try:
        os.fchmod(fd, file_mode())  # 0644 with the usual umask, as the CSVs (mkstemp makes 0600)
        if binary == "path":
            os.close(fd)
            write(tmp)
        else:
            with os.fdopen(fd, "wb" if binary else "w") as fh:
                write(fh)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _model(name: str, options: dict[str, Any]):
    from idkit.errors import ModelError
    from idkit.models import get_model

    try:
        return get_model(name, **options)
    except TypeError as exc:
        raise DataError(f"model {name}: bad --option: {exc}") from None
    except ModelError as exc:
        raise DataError(f"model {name}: {exc}") from None


def identify_main(argv: Sequence[str]) -> int:
    """``idkit identify``: fit model parameters to a CSV log and write ``result.json``."""
    ap = _Parser(prog="idkit identify", formatter_class=argparse.RawDescriptionHelpFormatter,
                 description="Identify model parameters from one or more CSV logs (grey-box, shared parameters,\n"
                             "one initial state per log).  Prints the estimates with units, 95 % intervals and the\n"
                             "fit; writes result.json only with --out.  Exit code 5 when the fit is rejected.",
                 epilog="example:\n  idkit identify --model piezo_boucwen --option input=u --data piezo.csv "
                        "--out result.json\n"
                        "  idkit identify --model ehs_pump --data run1.csv --data run2.csv --plots fit "
                        "--out result.json")
    ap.add_argument("--model", required=True,
                    help="model name (see 'idkit models'), plug-in name or plant file path/to/plant.py (required)")
    ap.add_argument("--data", required=True, action="append", metavar="LOG.csv",
                    help="a log; repeat for several experiments, shared parameters, one initial state each "
                         "(required)")
    ap.add_argument("--map", action="append", default=[], metavar="COLUMN=signal",
                    help="read model signal from log column COLUMN; repeatable (default: columns named as the "
                         "signals)")
    ap.add_argument("--fix", action="append", default=[], metavar="name=value",
                    help="hold a parameter at value; repeatable (default: every parameter fitted, except the few a model "
                         "holds by default, e.g. ehs_pump's manufacturer constants)")
    ap.add_argument("--free", action="append", default=[], metavar="name",
                    help="fit only these parameters, the others held at nominal; repeatable (default: every parameter "
                         "not in --fix nor held by the model's default)")
    ap.add_argument("--start", action="append", default=[], metavar="name=value",
                    help="start value of a fitted parameter (default: its nominal value)")
    ap.add_argument("--x0", action="append", default=[], metavar="STATE=value",
                    help="initial state value (start value when fitted, value when held), every log (default: "
                         "from the log, else the model's initial state)")
    ap.add_argument("--fix-x0", action="append", default=[], metavar="STATE",
                    help="hold this initial state (default: every initial state fitted)")
    ap.add_argument("--free-x0", action="append", default=[], metavar="STATE",
                    help="fit this initial state, with --no-fit-x0 (default: none)")
    ap.add_argument("--no-fit-x0", action="store_true", help="hold every initial state, from the log / --x0 / "
                                                              "model default (default: fitted)")
    ap.add_argument("--hold", choices=HOLDS, default=None,
                    help="input reconstruction between samples (default: automatic, printed: bandlimited when the log is "
                         "uniformly sampled and the input energy above 0.75 Nyquist is below 1e-8 of the total, "
                         "i.e. periodic and band-limited; else foh; a staircase from a DAC or sample-and-hold "
                         "wants zoh)")
    ap.add_argument("--option", action="append", default=[], metavar="key=value",
                    help="model build option, e.g. input=u for piezo_boucwen; see 'idkit models' (default: the "
                         "build defaults)")
    ap.add_argument("--time-column", default="t", metavar="NAME", help="time column of the logs (default: t)")
    ap.add_argument("--method", choices=METHODS, default="lm",
                    help="estimator: Levenberg-Marquardt on the simulated outputs, or multiple shooting "
                         "(default: lm)")
    ap.add_argument("--starts", type=int, default=None, metavar="N",
                    help="multi-start: most starts, 1 a single fit (default: 8)")
    ap.add_argument("--workers", type=int, default=None, metavar="N",
                    help="processes for the starts (default: the available cores)")
    ap.add_argument("--noise", action="append", default=[], metavar="OUTPUT=sigma",
                    help="noise level of an output (default: estimated from the log)")
    ap.add_argument("--substeps", type=int, default=None, metavar="N",
                    help="RK4 steps per sample interval (default: the fewest whose outputs agree with twice as "
                         "many; the result warns when doubling them would move an estimate)")
    ap.add_argument("--plots", default=None, metavar="DIR",
                    help="write measured-vs-simulated and residual plots here (default: none)")
    ap.add_argument("--allow-unidentifiable", action="store_true",
                    help="fit even when some parameters are not identifiable from the logs (default: exit 3)")
    ap.add_argument("--out", default=None, metavar="RESULT.json",
                    help="write the result here (default: not written, the result is printed)")
    a = ap.parse_args(list(argv))
    if a.out is not None:
        check_output_file(a.out, inputs=[*a.data, a.model if a.model.endswith(".py") else None])  # before any
        # work; never over a log or the plant file (issue 12)
    if a.plots is not None and Path(a.plots).exists() and not Path(a.plots).is_dir():
        raise DataError(f"--plots {a.plots}: exists and is not a folder")
    if a.starts is not None and a.starts < 1:
        raise DataError(f"--starts {a.starts}: must be >= 1")
    if a.workers is not None and a.workers < 1:
        raise DataError(f"--workers {a.workers}: must be >= 1")
    model = _model(a.model, parse_options(a.option))
    fixed = _parse_values(a.fix, "--fix")
    start = _parse_values(a.start, "--start")
    x0 = _parse_values(a.x0, "--x0")
    noise = _parse_values(a.noise, "--noise")
    both = sorted(set(fixed) & set(start))
    if both:
        raise DataError(f"--fix {both[0]}=... and --start {both[0]}=... contradict each other: a fixed parameter "
                        "has no start value")
    freed = sorted(set(fixed) & set(a.free))
    if freed:
        raise DataError(f"--fix {freed[0]}=... and --free {freed[0]} contradict each other")
    mapping = parse_mapping(a.map)
    datasets = []
    for path in a.data:
        log = read_log(path, time_column=a.time_column)
        data = _dataset(a.model, model, log, mapping, a.hold)
        datasets.append(data)
        print(f"idkit identify: {model.name} on {path}: {log.n} samples, hold {data.hold} ({data.hold_reason})",
              file=sys.stderr)
    res = identify(model, datasets, free=a.free or None, fixed=fixed, start=start, fit_x0=not a.no_fit_x0,
                   x0=x0 or None, fix_x0=a.fix_x0, free_x0=a.free_x0, noise=noise or None, method=a.method,
                   starts=a.starts, workers=a.workers, allow_unidentifiable=a.allow_unidentifiable,
                   substeps=a.substeps, progress=_progress)
    doc = res.to_json()
    from idkit.reporting.units import add_parameter_units

    units = add_parameter_units(doc, model)  # a unit beside each parameter ("-" dimensionless)
    doc["fit"].setdefault("units", {n: units[n] for n in doc["fit"]["rmse"] if n in units})
    doc["info"]["options"] = parse_options(a.option)
    doc["info"]["map"] = mapping
    base = online_baseline(model, datasets[0], res) if res.accepted else None
    if base is not None:
        doc["baseline_004"] = base
    if a.plots is not None:
        from idkit.identification.fitplots import plot_fit

        doc["plots"] = [str(p) for p in plot_fit(model, datasets, res, a.plots)]
    if a.out is not None:
        write_atomic(a.out, lambda fh: json.dump(to_jsonable(doc), fh, indent=2, allow_nan=False))
    _print_result(doc, units)
    if base is not None:
        print(format_baseline(base, res))
    print((f"wrote {a.out}" if a.out is not None else "result not written (give --out result.json)")
          + (f"; {len(doc['plots'])} plots in {a.plots}" if a.plots is not None else ""))
    # a rejected fit is written (for diagnosis, verdict.accepted false) and exits with FitRejectedError's code
    try:
        res.raise_if_rejected()
    except FitRejectedError as exc:
        stairs = [p for p, d in zip(a.data, datasets) if a.hold is None and d.hold != "zoh"
                  and looks_piecewise_constant(d.inputs)]
        if not stairs:
            raise
        raise FitRejectedError(f"{exc}; the input of {stairs[0]} looks piecewise constant (a staircase) but was "
                               f"reconstructed with hold {datasets[a.data.index(stairs[0])].hold}: if it comes "
                               f"from a DAC or a sample-and-hold, try --hold zoh", reasons=exc.reasons) from None
    return 0


def looks_piecewise_constant(u: np.ndarray, *, min_repeat: float = 0.5) -> bool:
    """Whether a sampled input looks like a staircase: most consecutive samples are exactly equal.

    Parameters
    ----------
    u : ndarray, shape (N,) or (N, nu)
        The input samples.
    min_repeat : float
        Fraction of exactly repeated consecutive samples (per input) needed, with at least one jump.
    """
    U = np.asarray(u, float).reshape(len(u), -1)
    if U.shape[0] < 3 or U.shape[1] == 0:
        return False
    d = np.diff(U, axis=0)
    same = np.mean(d == 0, axis=0)
    return bool(np.all(same >= min_repeat) and np.any(d != 0))


def _dataset(name: str, model: Any, log: Any, mapping: dict[str, str], hold: str | None) -> Dataset:
    """:func:`make_dataset`, with a missing signal column answered by the build option that reads the log's column."""
    import re

    try:
        return make_dataset(model, log, mapping, hold)
    except DataError as exc:
        msg = str(exc)
        m = re.search(r"missing column for model signal '([^']+)' \(use --map COLUMN=[^)]*\)", msg)
        if m is None:
            raise
        from idkit.cli.describe import option_hint

        hint = option_hint(name, m.group(1), list(log.columns))
        if hint is None:
            raise
        raise DataError(msg[:m.start()] + f"missing column for model signal '{m.group(1)}' (the log has column "
                        f"'{hint.rsplit('=', 1)[1]}': add {hint})" + msg[m.end():]) from None


def _print_result(doc: dict[str, Any], units: dict[str, str] | None = None) -> None:
    u = units or {}
    print(f"{'parameter':<10} {'value':>13} {'std':>11}  {'unit':<8} 95 % interval")
    for n, p in doc["parameters"].items():
        un = u.get(n, "")
        if p["fixed"]:
            print(f"{n:<10} {p['value']:>13.6g} {'(fixed)':>11}  {un:<8}")
        else:
            ci = p["ci95"] or [math.nan, math.nan]
            std = p["std"] if p["std"] is not None else math.nan
            print(f"{n:<10} {p['value']:>13.6g} {std:>11.3g}  {un:<8} [{ci[0]:.6g}, {ci[1]:.6g}]")
    per_log = doc["fit"].get("per_log") or [{"data": None, "rmse": doc["fit"]["rmse"],
                                             "nrmse_percent": doc["fit"]["nrmse_percent"]}]
    for f in per_log:  # one line per log and output
        tag = "" if len(per_log) == 1 else f" ({f['data']})"
        for n, v in f["rmse"].items():
            un = f" {u[n]}" if u.get(n) not in (None, "", "-") else ""
            print(f"fit {n}{tag}: rmse {v:.4g}{un}, nrmse {f['nrmse_percent'][n]:.3g} %")
    for k, row in enumerate(doc.get("initial_states", [])):
        tag = "" if len(doc["initial_states"]) == 1 else f" ({row['data']})"
        for n, e in row["states"].items():
            if e["fixed"]:
                print(f"{n + '(0)':<10} {e['value']:>13.6g} {'(held)':>11}  {u.get(n, ''):<8} {e['source']}{tag}")
            elif e.get("at_bound"):
                print(f"{n + '(0)':<10} {e['value']:>13.6g} {'-':>11}  {u.get(n, ''):<8} on its bound "
                      f"[{e['bounds'][0]:.4g}, {e['bounds'][1]:.4g}] (no interval){tag}")
            else:
                ci = e["ci95"] or [math.nan, math.nan]
                std = e["std"] if e["std"] is not None else math.nan
                print(f"{n + '(0)':<10} {e['value']:>13.6g} {std:>11.3g}  {u.get(n, ''):<8} [{ci[0]:.6g}, {ci[1]:.6g}]"
                      f"{tag}")
    s = doc["solver"]
    print(f"solver: {s['status']}, success {s['success']}, {s['iterations']} iterations, {s['wall_s']:.2f} s; "
          f"condition number {doc['identifiability']['condition_number']:.3g}; starts: "
          f"{s.get('starts_reached_best', 1)} of {s.get('starts_tried', 1)} reached the best minimum")
    for r in s.get("reasons", []):
        print(f"rejected: {r}")
    v = doc.get("verdict") or {}
    for w in v.get("warnings", []):
        print(f"warning: {w}")
    for nt in v.get("notes", []):
        print(f"note: {nt}")


def _read_params(path: str, model) -> tuple[dict[str, float], dict[str, Any]]:
    from idkit.jsonio import read_json

    doc = read_json(path, what="result file")
    params = doc.get("parameters") if isinstance(doc, dict) else None
    if not isinstance(params, dict):
        raise DataError("no 'parameters' table", file=path)
    # a result for another model, or one lacking parameters of this model, is refused (as certify does):
    # a missing parameter would silently take its nominal value
    if doc.get("model") != model.name:
        raise DataError(f"this result is for model {doc.get('model')!r}, not {model.name!r}" if
                        isinstance(doc.get("model"), str) else "no 'model' name (not an idkit identify result)",
                        file=path, column="model")
    missing = [n for n in model.parameters.names if n not in params]
    if missing:
        raise DataError(f"the result lacks parameter(s) {', '.join(missing)} of model {model.name} (neither "
                        f"identified nor listed as fixed)", file=path, column="parameters")
    vals: dict[str, float] = {}
    for n, entry in params.items():
        if n not in model.parameters:
            raise DataError(f"parameter {n!r} is not a parameter of model {model.name}", file=path)
        v = entry.get("value") if isinstance(entry, dict) else None
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise DataError(f"value missing or not a number (got {type(v).__name__})", file=path,
                            column=f"parameters.{n}.value")
        try:
            fv = float(v)
        except OverflowError:
            fv = math.inf
        if not math.isfinite(fv):
            raise DataError("value is not a finite number", file=path, column=f"parameters.{n}.value")
        lo, hi = model.parameters[n].lower, model.parameters[n].upper
        if not lo <= fv <= hi:
            raise DataError(f"{fv:g} is outside the declared bounds [{lo:g}, {hi:g}] of {model.name}", file=path,
                            column=f"parameters.{n}.value")
        vals[n] = fv
    from idkit.results import report_from_json

    report_from_json(doc, path).check_model(model)  # field types: fixed, std, ci95, x0 and its length (issue 12)
    return vals, doc


def predict_main(argv: Sequence[str]) -> int:
    """``idkit predict``: simulate identified parameters on another log, RMSE per output, plot."""
    ap = _Parser(prog="idkit predict", formatter_class=argparse.RawDescriptionHelpFormatter,
                 description="Simulate identified parameters on another log (initial state fitted, parameters\n"
                             "held) and print the RMSE per output; with --out also write the JSON and a plot\n"
                             "<out>.png beside it.",
                 epilog="example:\n  idkit predict --model piezo_boucwen --params result.json --data validation.csv\n"
                        "  idkit predict --model piezo_boucwen --params result.json --data validation.csv "
                        "--out pred.json")
    ap.add_argument("--model", required=True,
                    help="model name (see 'idkit models'), plug-in name or plant file path/to/plant.py (required)")
    ap.add_argument("--params", required=True, metavar="RESULT.json",
                    help="identification result, from identify --out (required)")
    ap.add_argument("--data", required=True, metavar="LOG.csv", help="the log to predict (required)")
    ap.add_argument("--map", action="append", default=[], metavar="COLUMN=signal",
                    help="read model signal from log column COLUMN; repeatable (default: columns named as the "
                         "signals)")
    ap.add_argument("--hold", choices=HOLDS, default=None,
                    help="input reconstruction between samples (default: automatic, printed: bandlimited when the log is "
                         "uniformly sampled and the input energy above 0.75 Nyquist is below 1e-8 of the total, "
                         "i.e. periodic and band-limited; else foh; a staircase from a DAC or sample-and-hold "
                         "wants zoh)")
    ap.add_argument("--option", action="append", default=None, metavar="key=value",
                    help="model build option (default: those recorded in the result file)")
    ap.add_argument("--time-column", default="t", metavar="NAME", help="time column of the log (default: t)")
    ap.add_argument("--no-fit-x0", action="store_true",
                    help="start from the model's initial state (default: initial state fitted)")
    ap.add_argument("--out", default=None, metavar="PRED.json",
                    help="write the prediction here and a plot beside it, .png (default: printed only)")
    a = ap.parse_args(list(argv))
    if a.out is not None:
        if Path(a.out).suffix.lower() != ".json":
            raise DesignError(f"--out {a.out!r}: predict writes JSON (and a .png next to it): give a .json file",
                              key="--out")
        ins = [a.data, a.params, a.model if a.model.endswith(".py") else None]  # never over an input (issue 12)
        check_output_file(a.out, inputs=ins)  # before any work
        check_output_file(str(Path(a.out).with_suffix(".png")), inputs=ins)
    # model options: from the command line, else those recorded in result.json
    pre_opts = parse_options(a.option) if a.option is not None else None
    if pre_opts is None:
        from idkit.jsonio import read_json

        try:
            doc0 = read_json(a.params, what="result file")
            info = doc0.get("info", {}) if isinstance(doc0, dict) else {}
            recorded = info.get("options", {}) if isinstance(info, dict) else {}
            pre_opts = recorded if isinstance(recorded, dict) else {}
        except DataError:
            pre_opts = {}  # _read_params reports the problem
    model = _model(a.model, pre_opts)
    vals, doc = _read_params(a.params, model)
    p = model.parameters.vector(vals)
    verdict = doc.get("verdict") if isinstance(doc, dict) else None
    if isinstance(verdict, dict) and verdict.get("accepted") is False:
        why = verdict.get("reasons")
        why = "; ".join(str(r) for r in why) if isinstance(why, list) and why else "no reason recorded"
        print(f"idkit predict: warning: {a.params} holds a rejected fit ({why}): its values are not an estimate "
              f"idkit vouches for", file=sys.stderr)
    log = read_log(a.data, time_column=a.time_column)
    data = _dataset(a.model, model, log, parse_mapping(a.map), a.hold)
    from idkit.identification.discretization import prediction_substeps
    from idkit.identification.openloop import OpenLoop

    ns = prediction_substeps(model, data, p, doc.get("info") if isinstance(doc, dict) else None)
    x0 = model.x0 if a.no_fit_x0 else fit_initial_state(model, data, p, substeps=ns)
    ol = OpenLoop(model, data.time, data.inputs, data.hold, ns)
    Y = ol.outputs(p, x0)
    bad = np.nonzero(~np.all(np.isfinite(np.asarray(Y, dtype=float)), axis=1))[0]
    if bad.size:
        i = int(bad[0])
        raise DataError(f"the simulated outputs are not finite from t = {data.time[i]:g} (data row {i + 1}): an "
                        "input or parameter value out of the model's working range", file=a.data)
    out: dict[str, Any] = {"model": model.name, "params": a.params, "data": a.data, "hold": data.hold,
                           "hold_reason": data.hold_reason, "substeps": ns, "x0": [float(v) for v in x0],
                           "x0_fitted": not a.no_fit_x0, "rmse": {}, "nrmse_percent": {}}
    for j, n in enumerate(model.output_names):
        if n in data.outputs:
            e = data.outputs[n] - Y[:, j]
            out["rmse"][n] = float(np.sqrt(np.mean(e**2)))
            sd = float(np.std(data.outputs[n]))
            out["nrmse_percent"][n] = float(100 * out["rmse"][n] / sd) if sd > 0 else math.nan
    from idkit.reporting.units import model_units

    units = model_units(model)
    out["units"] = {n: units[n] for n in out["rmse"] if n in units}  # unit of each output's rmse
    if a.out is not None:
        png = str(Path(a.out).with_suffix(".png"))
        out["plot"] = png
        _plot(png, data, model, Y)
        write_atomic(a.out, lambda fh: json.dump(to_jsonable(out), fh, indent=2, allow_nan=False))
    print(f"predict: input hold {data.hold}" + (f" ({data.hold_reason})" if data.hold_reason else ""))
    for n, v in out["rmse"].items():
        un = f" {out['units'][n]}" if out["units"].get(n) not in (None, "", "-") else ""
        print(f"predict {n}: rmse {v:.4g}{un}, nrmse {out['nrmse_percent'][n]:.3g} %")
    print(f"wrote {a.out} and {out['plot']}" if a.out is not None else "prediction not written (give --out pred.json)")
    return 0


def _plot(png: str, data: Dataset, model, Y: np.ndarray) -> None:
    from idkit.identification.fitplots import plot_prediction  # the pipeline's figure (units, error axis)

    plot_prediction(png, model, data, Y)
