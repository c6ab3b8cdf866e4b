"""``idkit identify`` and ``idkit predict``.

``idkit identify --model NAME --data LOG.csv [--data LOG2.csv ...] [--map COLUMN=signal ...]
[--fix name=value ...] [--free name ...] [--start name=value ...] [--start-from result.json]
[--x0 STATE=value ...] [--fix-x0 STATE ...] [--free-x0 STATE ...] [--no-fit-x0]
[--hold zoh|foh|bandlimited] [--trim T0:T1] [--resample DT] [--lowpass HZ] [--detrend constant|linear]
[--split FRACTION] [--method lm|multiple-shooting] [--starts N] [--max-iter N] [--workers N]
[--noise OUTPUT=sigma ...] [--plots DIR] [--option key=value ...] [--allow-unidentifiable] [-v]
[--out result.json]`` (the result is printed; ``result.json`` is written only with ``--out``)

Several ``--data`` logs are fitted together (shared parameters, one initial
state per log, columns may differ).  A fit that fails its acceptance checks
(stationarity, lack of fit, the model's declared constraints, finiteness) is
written with ``verdict.accepted: false`` and the reasons, and the command
exits with code 5 ("fit rejected", :class:`~idkit.errors.FitRejectedError`).
Progress goes to stderr: one line per stage and per start of the
multi-start; ``-v`` adds the Levenberg-Marquardt iteration table.
``--start-from`` starts the fitted parameters at an earlier result's values;
``--split F`` fits on the first fraction ``F`` of each log and reports the fit
on the rest (``validation`` in ``result.json``).  The preprocessing options
(:mod:`idkit.cli.logargs`) apply to every log after reading it, and are
recorded in ``info.preprocessing``.

``idkit predict --model NAME [--params result.json] [--set name=value ...] --data LOG.csv
[--x0 STATE=value ...] [--no-fit-x0] [--out pred.json]`` simulates the identified model (or
the given values, ``--set``, over the result's or the nominal ones) on another log (initial
state fitted from ``--x0`` start values, or held at them with ``--no-fit-x0``; parameters held)
and prints the RMSE, NRMSE and fit % per output; only with ``--out`` does it write the JSON,
the series ``<out>.csv`` (``t``, ``<y>_predicted``, ``<y>_measured``, ``<y>_error``) and a
plot ``<out>.png`` next to it.

Closed loop: ``--controller CTRL.py[:factory] [--gains name=value ...]`` fits a
log taken under that known feedback (:mod:`idkit.identification.closedloop`):
the reference columns are the input, the logged actuator column (named as
the plant's input) is fitted as an output, the controller's states are held
at their initial values; ``result.json`` is the plant's (``info.closed_loop``
records the controller and gains), and ``predict --controller`` simulates
the loop again.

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
from typing import Any, Mapping, Sequence

import numpy as np

from idkit.cli.main import OneLineParser, usage_hint
from idkit.cli.logargs import add_log_arguments, preprocessing_record, read_preprocessed
from idkit.errors import DataError, DesignError, FitRejectedError
from idkit.identification.baseline import format_baseline, online_baseline
from idkit.identification.estimator import METHODS, Dataset, identify, make_dataset, resolve_free_fixed
from idkit.identification.logs import parse_mapping
from idkit.identification.prediction import fit_figures, series_csv, simulate_log
from idkit.identification.preprocess import split as split_log
from idkit.jsonio import check_output_file, file_mode, to_jsonable

__all__ = ["identify_main", "predict_main", "parse_options", "write_atomic"]


class _Parser(OneLineParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        # the dispatcher names the command; a "did you mean" for a mistyped option or choice
        raise DataError(f"{' '.join(message.split())}{usage_hint(self, message)} (see {self.prog} --help)")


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


def _identify_parser() -> _Parser:
    ap = _Parser(prog="idkit identify", formatter_class=argparse.RawDescriptionHelpFormatter,
                 description="Identify model parameters from one or more CSV logs (grey-box, shared parameters,\n"
                             "one initial state per log).  Prints the estimates with units, 95 % intervals and the\n"
                             "fit; writes result.json only with --out.  Exit code 5 when the fit is rejected.",
                 epilog="example:\n  idkit identify --model piezo_boucwen --option input=u --data piezo.csv "
                        "--out result.json\n"
                        "  idkit identify --model ehs_pump --data run1.csv --data run2.csv --plots fit "
                        "--out result.json\n"
                        "  idkit identify --model piezo_boucwen --option input=u --data piezo.csv --split 0.7 "
                        "--start-from result.json --max-iter 50 -v")
    ap.add_argument("--model", required=True,
                    help="model name (see 'idkit models'), plug-in name or plant file path/to/plant.py (required)")
    ap.add_argument("--data", required=True, action="append", metavar="LOG.csv",
                    help="a log; repeat for several experiments, shared parameters, one initial state each "
                         "(required)")
    ap.add_argument("--fix", action="append", default=[], metavar="name=value",
                    help="hold a parameter at value; repeatable (default: every parameter fitted, except the few a model "
                         "holds by default, e.g. ehs_pump's manufacturer constants)")
    ap.add_argument("--free", action="append", default=[], metavar="name",
                    help="fit only these parameters, the others held at nominal; repeatable (default: every parameter "
                         "not in --fix nor held by the model's default)")
    ap.add_argument("--start", action="append", default=[], metavar="name=value",
                    help="start value of a fitted parameter (default: its nominal value, or --start-from)")
    ap.add_argument("--start-from", default=None, metavar="RESULT.json",
                    help="start the fitted parameters at the values of an earlier result of this model; --start "
                         "overrides single values (default: nominal values)")
    ap.add_argument("--x0", action="append", default=[], metavar="STATE=value",
                    help="initial state value (start value when fitted, value when held), every log (default: "
                         "from the log, else the model's initial state)")
    ap.add_argument("--fix-x0", action="append", default=[], metavar="STATE",
                    help="hold this initial state (default: every initial state fitted)")
    ap.add_argument("--free-x0", action="append", default=[], metavar="STATE",
                    help="fit this initial state, with --no-fit-x0 (default: none)")
    ap.add_argument("--no-fit-x0", action="store_true", help="hold every initial state, from the log / --x0 / "
                                                              "model default (default: fitted)")
    ap.add_argument("--option", action="append", default=[], metavar="key=value",
                    help="model build option, e.g. input=u for piezo_boucwen; see 'idkit models' (default: the "
                         "build defaults)")
    add_log_arguments(ap)
    _add_loop_arguments(ap)
    ap.add_argument("--split", type=float, default=None, metavar="FRACTION",
                    help="fit on the first FRACTION of each log and report the fit on the rest (validation) "
                         "(default: fit on the whole log)")
    ap.add_argument("--method", choices=METHODS, default="lm",
                    help="estimator: Levenberg-Marquardt on the simulated outputs, multiple shooting, or the "
                         "K-step-ahead prediction error for marginally stable or unstable plants (--horizon K) "
                         "(default: lm)")
    ap.add_argument("--horizon", type=int, default=None, metavar="K",
                    help="with --method prediction: fit the K-step-ahead prediction error (the log cut into "
                         "segments of K+1 samples, each with its initial state fitted) (default: none)")
    ap.add_argument("--starts", type=int, default=None, metavar="N",
                    help="multi-start: most starts, 1 a single fit (default: 8)")
    ap.add_argument("--max-iter", type=int, default=100, metavar="N",
                    help="iterations per local fit (default: 100)")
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
    ap.add_argument("-v", "--verbose", action="store_true",
                    help="print the iteration table of the final fits on stderr (default: one line per stage "
                         "and per start)")
    ap.add_argument("--out", default=None, metavar="RESULT.json",
                    help="write the result here (default: not written, the result is printed)")
    return ap


def _add_loop_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--controller", default=None, metavar="CTRL.py[:factory]",
                    help="the log was taken under this known feedback (a file whose controller(plant) returns a "
                         "Controller): the loop is simulated, the reference columns are the input and the logged "
                         "actuator column is an output to fit (default: open loop)")
    ap.add_argument("--gains", action="append", default=[], metavar="name=value",
                    help="gain of the --controller; repeatable (default: its nominal gains)")


def _loop_model(a: argparse.Namespace, plant: Any) -> tuple[Any, dict[str, Any] | None]:
    """The model to fit: the plant, or the closed loop with ``--controller`` (and its record)."""
    if a.controller is None:
        if a.gains:
            raise DataError("--gains needs --controller")
        return plant, None
    from idkit.identification.closedloop import closed_loop_model, controller_state_names, load_controller

    ctrl = load_controller(a.controller, plant)
    gains = _parse_values(a.gains, "--gains")
    loop = closed_loop_model(plant, ctrl, gains)
    rec = {"controller": a.controller, "controller_name": ctrl.name,
           "gains": dict(zip(ctrl.gains.names, ctrl.gains.vector(gains).tolist())) if len(ctrl.gains) else {},
           "controller_states": controller_state_names(ctrl), "references": loop.input_names,
           "actuator_outputs": plant.input_names, "plant": plant.name}
    return loop, rec


def _check_identify_args(a: argparse.Namespace) -> None:
    """Checks made before any work (nothing is read or written when they fail)."""
    if a.out is not None:
        check_output_file(a.out, inputs=[*a.data, a.model if a.model.endswith(".py") else None])  # before any
        # work; never over a log or the plant file (issue 12)
    if a.plots is not None and Path(a.plots).exists() and not Path(a.plots).is_dir():
        raise DataError(f"--plots {a.plots}: exists and is not a folder")
    if a.plots is not None:  # before any work: no figure replaces a log, the plant file or --out (issue 21)
        from idkit.identification.fitplots import check_plot_targets

        check_plot_targets(a.plots, len(a.data), [*a.data, a.model if a.model.endswith(".py") else None, a.out])
    for opt, v in (("--starts", a.starts), ("--workers", a.workers), ("--max-iter", a.max_iter)):
        if v is not None and v < 1:
            raise DataError(f"{opt} {v}: must be >= 1")
    if a.split is not None and not 0 < a.split < 1:
        raise DataError(f"--split {a.split:g}: must be a fraction in (0, 1)")


def _identify_values(a: argparse.Namespace) -> tuple[dict[str, float], dict[str, float], dict[str, float],
                                                     dict[str, float]]:
    """``--fix``, ``--start``, ``--x0`` and ``--noise`` parsed, and their contradictions refused."""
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
    return fixed, start, x0, noise


def _start_from(path: str, model: Any, free: Sequence[str], fixed: Mapping[str, float]) -> dict[str, float]:
    """Start values of the parameters this fit estimates, from an earlier result of the same model."""
    vals, _ = _read_params(path, model)
    free_l, _ = resolve_free_fixed(model, list(free) or None, dict(fixed), {})
    return {n: vals[n] for n in free_l if n in vals}


def _read_logs(a: argparse.Namespace, model: Any, mapping: dict[str, str]) -> tuple[list[Dataset], list[Dataset]]:
    """The estimation datasets and, with ``--split``, the validation datasets (one per log)."""
    est, val = [], []
    for path in a.data:
        log = read_preprocessed(path, a)
        parts = split_log(log, a.split) if a.split is not None else (log,)
        data = _dataset(a.model, model, parts[0], mapping, a.hold)
        est.append(data)
        if a.split is not None:
            val.append(_dataset(a.model, model, parts[1], mapping, data.hold if a.hold is None else a.hold))
        print(f"idkit identify: {model.name} on {data.path}: {data.time.size} samples, hold {data.hold} "
              f"({data.hold_reason})", file=sys.stderr)
    return est, val


def _validation(model: Any, res: Any, val: Sequence[Dataset]) -> list[dict[str, Any]]:
    """The fit on the validation parts (initial state fitted, parameters held at the estimate)."""
    p = model.parameters.vector(dict(zip(res.names, res.values)))
    out = []
    for d in val:
        sim = simulate_log(model, d, p, info=res.info)
        out.append({"data": d.path, "samples": int(d.time.size), **fit_figures(model, d, sim.outputs)})
    return out


def _result_doc(a: argparse.Namespace, model: Any, res: Any, mapping: dict[str, str]) -> tuple[dict[str, Any],
                                                                                             dict[str, str]]:
    doc = res.to_json()
    from idkit.reporting.units import add_parameter_units

    units = add_parameter_units(doc, model)  # a unit beside each parameter ("-" dimensionless)
    doc["fit"].setdefault("units", {n: units[n] for n in doc["fit"]["rmse"] if n in units})
    doc["info"]["options"] = parse_options(a.option)
    doc["info"]["map"] = mapping
    doc["info"]["preprocessing"] = {**preprocessing_record(a), **({"split": a.split} if a.split is not None else {})}
    if a.start_from is not None:
        doc["info"]["start_from"] = a.start_from
    return doc, units


def identify_main(argv: Sequence[str]) -> int:
    """``idkit identify``: fit model parameters to a CSV log and write ``result.json``."""
    a = _identify_parser().parse_args(list(argv))
    _check_identify_args(a)
    plant = _model(a.model, parse_options(a.option))
    model, loop = _loop_model(a, plant)
    fixed, start, x0, noise = _identify_values(a)
    mapping = parse_mapping(a.map)
    if a.start_from is not None:
        start = {**_start_from(a.start_from, plant, a.free, fixed), **start}
    datasets, val = _read_logs(a, model, mapping)
    held_xc = [s_ for s_ in (loop or {}).get("controller_states", []) if s_ not in a.free_x0]  # known: held
    res = identify(model, datasets, free=a.free or None, fixed=fixed, start=start, fit_x0=not a.no_fit_x0,
                   x0=x0 or None, fix_x0=list(a.fix_x0) + held_xc, free_x0=a.free_x0, noise=noise or None,
                   method=a.method,
                   starts=a.starts, workers=a.workers, allow_unidentifiable=a.allow_unidentifiable,
                   substeps=a.substeps, max_iter=a.max_iter, progress=_progress, verbose=a.verbose,
                   horizon=a.horizon)
    doc, units = _result_doc(a, model, res, mapping)
    if loop is not None:  # the result is the plant's: usable by predict, certify and simulate as any other
        doc["model"] = plant.name
        doc["info"]["closed_loop"] = {**loop, "x0": doc["x0"]}
        doc["x0"] = doc["x0"][:plant.nx]
    if val:
        doc["validation"] = _validation(model, res, val)
    base = online_baseline(model, datasets[0], res) if res.accepted and loop is None else None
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
    _raise_if_rejected(a, res, datasets)
    return 0


def _raise_if_rejected(a: argparse.Namespace, res: Any, datasets: Sequence[Dataset]) -> None:
    """A rejected fit (written, for diagnosis) exits with FitRejectedError's code, with a staircase hint."""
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
    pred = (doc.get("info") or {}).get("prediction")
    per_log = doc["fit"].get("per_log") or [{"data": None, "rmse": doc["fit"]["rmse"],
                                             "nrmse_percent": doc["fit"]["nrmse_percent"]}]
    if pred:  # one line per output over every segment, not one per segment
        per_log = [{"data": f"{pred['horizon']}-step-ahead, {pred['segments']} segments", "rmse": doc["fit"]["rmse"],
                    "nrmse_percent": doc["fit"]["nrmse_percent"]}, {}]
    for f in per_log:  # one line per log and output
        if not f:
            continue
        tag = "" if len(per_log) == 1 else f" ({f['data']})"
        for n, v in f["rmse"].items():
            un = f" {u[n]}" if u.get(n) not in (None, "", "-") else ""
            print(f"fit {n}{tag}: rmse {v:.4g}{un}, nrmse {f['nrmse_percent'][n]:.3g} %")
    for f in doc.get("validation", []):
        for n, v in f["rmse"].items():
            un = f" {u[n]}" if u.get(n) not in (None, "", "-") else ""
            print(f"validation {n} ({f['data']}): rmse {v:.4g}{un}, nrmse {f['nrmse_percent'][n]:.3g} %, "
                  f"fit {f['fit_percent'][n]:.3g} %")
    for k, row in enumerate(doc.get("initial_states", []) if not pred else []):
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
    cm = doc.get("info", {}).get("covariance_method") or {}
    if str(cm.get("method", "")).startswith("sandwich"):
        bw = cm.get("bandwidth") or []
        bw_text = f"{bw[0]}" if len(bw) == 1 else f"{min(bw)}-{max(bw)} over {len(bw)} logs" if bw else "?"
        why = str(cm.get("reason", ""))
        print(f"intervals: {cm['method']}, Bartlett bandwidth {bw_text} samples"
              f" ({why if len(why) < 200 else why[:197] + '...'})")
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
                        file=path, key="model")
    missing = [n for n in model.parameters.names if n not in params]
    if missing:
        raise DataError(f"the result lacks parameter(s) {', '.join(missing)} of model {model.name} (neither "
                        f"identified nor listed as fixed)", file=path, key="parameters")
    vals: dict[str, float] = {}
    for n, entry in params.items():
        if n not in model.parameters:
            raise DataError(f"parameter {n!r} is not a parameter of model {model.name}", file=path)
        v = entry.get("value") if isinstance(entry, dict) else None
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise DataError(f"value missing or not a number (got {type(v).__name__})", file=path,
                            key=f"parameters.{n}.value")
        try:
            fv = float(v)
        except OverflowError:
            fv = math.inf
        if not math.isfinite(fv):
            raise DataError("value is not a finite number", file=path, key=f"parameters.{n}.value")
        lo, hi = model.parameters[n].lower, model.parameters[n].upper
        if not lo <= fv <= hi:
            raise DataError(f"{fv:g} is outside the declared bounds [{lo:g}, {hi:g}] of {model.name}", file=path,
                            key=f"parameters.{n}.value")
        vals[n] = fv
    from idkit.results import report_from_json

    report_from_json(doc, path).check_model(model)  # field types: fixed, std, ci95, x0 and its length (issue 12)
    return vals, doc


def _predict_parser() -> _Parser:
    ap = _Parser(prog="idkit predict", formatter_class=argparse.RawDescriptionHelpFormatter,
                 description="Simulate identified (or given) parameter values on another log (initial state\n"
                             "fitted, parameters held) and print the RMSE per output; with --out also write the\n"
                             "JSON, the series as a CSV and a plot .png beside it.",
                 epilog="example:\n  idkit predict --model piezo_boucwen --params result.json --data validation.csv\n"
                        "  idkit predict --model piezo_boucwen --params result.json --data validation.csv "
                        "--out pred.json\n"
                        "  idkit predict --model piezo_boucwen --option input=u --set D=0.15 --set F=1.0 "
                        "--data validation.csv --no-fit-x0 --x0 x=0")
    ap.add_argument("--model", required=True,
                    help="model name (see 'idkit models'), plug-in name or plant file path/to/plant.py (required)")
    ap.add_argument("--params", default=None, metavar="RESULT.json",
                    help="identification result, from identify --out (default: the model's nominal values, "
                         "with --set)")
    ap.add_argument("--set", action="append", default=[], metavar="name=value",
                    help="evaluate this parameter value instead of the result's; repeatable (default: none)")
    ap.add_argument("--data", required=True, metavar="LOG.csv", help="the log to predict (required)")
    add_log_arguments(ap)
    _add_loop_arguments(ap)
    ap.add_argument("--option", action="append", default=None, metavar="key=value",
                    help="model build option (default: those recorded in the result file)")
    ap.add_argument("--x0", action="append", default=[], metavar="STATE=value",
                    help="initial state: start value of the fit, or the value with --no-fit-x0 (default: from "
                         "the log's first samples, else the model's)")
    ap.add_argument("--no-fit-x0", action="store_true",
                    help="start from the model's initial state and --x0 (default: initial state fitted)")
    ap.add_argument("--out", default=None, metavar="PRED.json",
                    help="write the prediction here, the series as .csv and a plot as .png beside it (default: "
                         "printed only)")
    return ap


def _predict_outputs(a: argparse.Namespace) -> list[str]:
    """The files predict writes (checked before any work), the JSON first."""
    if a.out is None:
        return []
    if Path(a.out).suffix.lower() != ".json":
        raise DesignError(f"--out {a.out!r}: predict writes JSON (and a .csv and a .png next to it): give a .json "
                          f"file", key="--out")
    outs = [a.out, str(Path(a.out).with_suffix(".csv")), str(Path(a.out).with_suffix(".png"))]
    ins = [a.data, a.params, a.model if a.model.endswith(".py") else None]  # never over an input (issue 12)
    for f in outs:
        check_output_file(f, inputs=ins)
    return outs


def _recorded_options(path: str | None) -> dict[str, Any]:
    """The model build options recorded in a result file (empty when none or unreadable)."""
    if path is None:
        return {}
    from idkit.jsonio import read_json

    try:
        doc0 = read_json(path, what="result file")
    except DataError:
        return {}  # _read_params reports the problem
    info = doc0.get("info", {}) if isinstance(doc0, dict) else {}
    recorded = info.get("options", {}) if isinstance(info, dict) else {}
    return recorded if isinstance(recorded, dict) else {}


def _predict_parameters(a: argparse.Namespace, model: Any) -> tuple[np.ndarray, dict[str, Any] | None]:
    """The parameter vector to evaluate: the result's values (or nominal ones) with ``--set`` applied, checked."""
    doc = None
    vals: dict[str, float] = {}
    if a.params is not None:
        vals, doc = _read_params(a.params, model)
        verdict = doc.get("verdict") if isinstance(doc, dict) else None
        if isinstance(verdict, dict) and verdict.get("accepted") is False:
            why = verdict.get("reasons")
            why = "; ".join(str(r) for r in why) if isinstance(why, list) and why else "no reason recorded"
            print(f"idkit predict: warning: {a.params} holds a rejected fit ({why}): its values are not an estimate "
                  f"idkit vouches for", file=sys.stderr)
    elif not a.set:
        raise DataError("give --params RESULT.json, or parameter values with --set name=value")
    given = _parse_values(a.set, "--set")
    for n, v in given.items():
        if n not in model.parameters:
            raise DataError(f"--set {n}: unknown parameter of model {model.name} (known: "
                            f"{', '.join(model.parameters.names)})")
        lo, hi = model.parameters[n].lower, model.parameters[n].upper
        if not lo <= v <= hi:
            raise DataError(f"--set {n}={v:g}: outside the declared bounds [{lo:g}, {hi:g}]")
    return model.parameters.vector({**vals, **given}), doc


def predict_main(argv: Sequence[str]) -> int:
    """``idkit predict``: simulate identified or given parameters on another log, RMSE per output, series, plot."""
    a = _predict_parser().parse_args(list(argv))
    outs = _predict_outputs(a)
    opts = parse_options(a.option) if a.option is not None else _recorded_options(a.params)
    plant = _model(a.model, opts)
    p, doc = _predict_parameters(a, plant)
    model, _ = _loop_model(a, plant)  # the closed loop with --controller (same parameters)
    x0 = _parse_values(a.x0, "--x0")
    data = _dataset(a.model, model, read_preprocessed(a.data, a), parse_mapping(a.map), a.hold)
    info = doc.get("info") if isinstance(doc, dict) else None
    sim = simulate_log(model, data, p, info=info, x0=x0 or None, fit_x0=not a.no_fit_x0)
    fig = fit_figures(model, data, sim.outputs)
    out: dict[str, Any] = {"model": model.name, "params": a.params, "set": _parse_values(a.set, "--set"),
                           "data": a.data, "hold": data.hold, "hold_reason": data.hold_reason,
                           "substeps": sim.substeps, "x0": [float(v) for v in sim.x0], "x0_fitted": sim.x0_fitted,
                           "preprocessing": preprocessing_record(a), **fig}
    from idkit.reporting.units import model_units

    units = model_units(model)
    out["units"] = {n: units[n] for n in out["rmse"] if n in units}  # unit of each output's rmse
    if outs:
        out["series"], out["plot"] = outs[1], outs[2]
        write_atomic(outs[1], lambda fh: series_csv(model, data, sim.outputs, fh))
        _plot(outs[2], data, model, sim.outputs)
        write_atomic(a.out, lambda fh: json.dump(to_jsonable(out), fh, indent=2, allow_nan=False))
    print(f"predict: input hold {data.hold}" + (f" ({data.hold_reason})" if data.hold_reason else ""))
    for n, v in out["rmse"].items():
        un = f" {out['units'][n]}" if out["units"].get(n) not in (None, "", "-") else ""
        print(f"predict {n}: rmse {v:.4g}{un}, nrmse {out['nrmse_percent'][n]:.3g} %, fit {out['fit_percent'][n]:.3g} %")
    print(f"wrote {a.out}, {outs[1]} and {outs[2]}" if outs else "prediction not written (give --out pred.json)")
    return 0


def _plot(png: str, data: Dataset, model, Y: np.ndarray) -> None:
    from idkit.identification.fitplots import plot_prediction  # the pipeline's figure (units, error axis)

    plot_prediction(png, model, data, Y)
