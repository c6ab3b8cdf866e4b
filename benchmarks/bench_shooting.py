"""Multiple shooting (IPOPT) against Levenberg-Marquardt, measured in one run.

    .venv/bin/python benchmarks/bench_shooting.py [--skip-ehs]

Cases (every estimator fits the same log from the same start, initial states
fitted, the default acceptance checks):

1. piezo_boucwen, data/piezo_multisine.csv (10 s at 1 kHz, idkit's own simulator,
   truth = Section IV values), 6 free (M, n fixed), start 20-30 % off;
2. piezo_boucwen, a log from the independent scipy simulator of
   tests/shooting_sim.py (solve_ivp DOP853 of eqs. 1-3, no idkit code), 10 s at
   1 kHz, truth 15-40 % away from the model defaults, initial state away
   from rest; fitted from the model defaults, and from a start 3x off;
3. ehs_pump, data/ehs_random.csv (20 s at 2 ms), the default 8 free, start
   20-35 % off.

Estimators: ``lm`` = :func:`identify` with ``starts=1`` (one local
Levenberg-Marquardt fit, the fair local baseline); ``lm-ms8`` = :func:`identify`
with its defaults (multi-start, up to 8 starts on the available cores);
``shoot`` = :func:`identify_multiple_shooting` with its defaults.  The
multiple-shooting fit is run twice: the first call may compile its NLP
derivatives (cached under a structural key), the second shows the cached
cost; the ratio is taken on the second.  Figures are wall-clock on a shared
2-core machine and noisy under load.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any, Callable

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from shooting_sim import TRUE_OFF, X0_OFF, piezo_log  # noqa: E402

from idkit.identification.estimator import identify, make_dataset  # noqa: E402
from idkit.identification.logs import Log, read_log  # noqa: E402
from idkit.identification.shooting import identify_multiple_shooting  # noqa: E402
from idkit.models import get_model  # noqa: E402

DATA = ROOT / "data"
PIEZO_TRUE = {"D": 0.15, "F": 1.0, "mu1": 1.0, "mu2": 1.0, "beta": 1.0, "chi": 0.5}
PIEZO_START = {"D": 0.2, "F": 1.2, "mu1": 0.8, "mu2": 1.2, "beta": 1.3, "chi": 0.4}
FAR_START = {"D": 0.5, "F": 3.0, "mu1": 0.3, "mu2": 3.0, "beta": 5.0, "chi": -1.0}
EHS_START = {"M": 12.0, "b1": 5.0, "b23": 200.0, "V10": 4.0e-4, "V20": 3.2e-4, "C_cli": 1.2e-10, "D1": 5.0e-7,
             "beta_e": 7e8}


def _row(label: str, fn: Callable[[], Any], truth: dict[str, float]) -> dict[str, Any]:
    t0 = time.perf_counter()
    try:
        res = fn()
    except Exception as exc:  # a benchmark reports a failure instead of stopping
        print(f"  {label:8s} FAILED: {type(exc).__name__}: {exc}", flush=True)
        return {"wall": time.perf_counter() - t0, "ok": False}
    wall = time.perf_counter() - t0
    errs = {n: res.value(n) / v - 1 for n, v in truth.items()}
    z = {n: (res.value(n) - v) / res.std[res.names.index(n)] for n, v in truth.items()}
    inside = sum(res.ci_low[res.names.index(n)] <= v <= res.ci_high[res.names.index(n)] for n, v in truth.items())
    rmse = ", ".join(f"{k} {v:.4g}" for k, v in res.fit["rmse"].items())
    worst = max(errs, key=lambda n: abs(errs[n]))
    extra = ""
    if "ipopt_status" in res.solver:
        c = res.info.get("compile_nlp", {})
        extra = (f", IPOPT {res.solver['ipopt_status']}, defect {res.solver['max_defect']:.1e}, "
                 f"NLP compile {c.get('compile_s', 0.0):.1f} s (cache hit {c.get('cache_hit')})")
    elif "starts_tried" in res.solver:
        extra = f", starts {res.solver['starts_reached_best']}/{res.solver['starts_tried']} at the best"
    print(f"  {label:8s} {wall:7.2f} s  {res.solver['iterations']:4d} it  {res.solver['status']:9s} rmse [{rmse}]  "
          f"max |rel err| {abs(errs[worst]):.2e} ({worst}), max |z| {max(abs(v) for v in z.values()):.2f}, "
          f"truth in 95 % CI {inside}/{len(truth)}{extra}", flush=True)
    if not res.solver["success"]:
        print(f"           reasons: {'; '.join(res.solver.get('reasons', []))}", flush=True)
    return {"wall": wall, "ok": bool(res.solver["success"]), "res": res}


def _compare(title: str, model: Any, ds: Any, truth: dict[str, float], **kw: Any) -> None:
    print(title, flush=True)
    lm = _row("lm", lambda: identify(model, ds, starts=1, **kw), truth)
    lm8 = _row("lm-ms8", lambda: identify(model, ds, **kw), truth)
    _row("shoot", lambda: identify_multiple_shooting(model, ds, **kw), truth)
    sh = _row("shoot", lambda: identify_multiple_shooting(model, ds, **kw), truth)
    if lm["ok"] and sh["ok"]:
        d = max(abs(sh["res"].value(n) - lm["res"].value(n)) / lm["res"].std[lm["res"].names.index(n)]
                for n in truth)
        print(f"  time ratio shoot (cached) / lm {sh['wall'] / lm['wall']:.2f}, shoot / lm-ms8 "
              f"{sh['wall'] / lm8['wall']:.2f}; largest |shoot - lm| = {d:.1e} standard deviations", flush=True)
    else:
        print(f"  converged: lm {lm['ok']}, lm-ms8 {lm8['ok']}, shoot {sh['ok']}", flush=True)


def main(argv: list[str] | None = None) -> int:
    """Run the comparison and print the figures."""
    args = sys.argv[1:] if argv is None else argv
    piezo = get_model("piezo_boucwen", input="u")
    fixed = {"M": 1.0, "n": 2.0}
    ds = make_dataset(piezo, read_log(DATA / "piezo_multisine.csv"))
    _compare("piezo_boucwen, data/piezo_multisine.csv, 10 s at 1 kHz, 6 free, start 20-30 % off:", piezo, ds,
             PIEZO_TRUE, fixed=fixed, start=PIEZO_START)
    t0 = time.perf_counter()
    L = piezo_log(n=10000, dt=1e-3, input_seed=3, noise_seed=3)
    print(f"(independent scipy log simulated in {time.perf_counter() - t0:.1f} s; x0 = {X0_OFF})", flush=True)
    ds = make_dataset(piezo, Log("shooting_sim.csv", L["t"], {"u": L["u"], "x": L["x"]}))
    truth = {n: TRUE_OFF[n] for n in PIEZO_TRUE}
    _compare("piezo_boucwen, independent scipy log, 10 s at 1 kHz, from the model defaults:", piezo, ds, truth,
             fixed=fixed)
    _compare("piezo_boucwen, independent scipy log, from a start 3x off:", piezo, ds, truth, fixed=fixed,
             start=FAR_START)
    if "--skip-ehs" not in args:
        ehs = get_model("ehs_pump", form="physical")
        ds = make_dataset(ehs, read_log(DATA / "ehs_random.csv"))
        truth = {n: ehs.parameters[n].nominal for n in EHS_START}
        _compare("ehs_pump, data/ehs_random.csv, 20 s at 2 ms, default 8 free, start 20-35 % off:", ehs, ds, truth,
                 start=EHS_START)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
