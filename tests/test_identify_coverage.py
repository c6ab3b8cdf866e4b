"""Slow coverage study on logs from the independent simulators (tests/independent_sims.py), idkit's defaults.

Run: ``.venv/bin/python -m pytest -m slow -s tests/test_identify_coverage.py``
(``IDKIT_COVERAGE_SEEDS=N`` sets the seeds per model, default 40).

Per model and seed, a log that starts away from the model's defaults is
fitted with the defaults (initial state from the log, multi-start, verdict).
Required:

* pooled 95 % coverage of the free parameters' intervals over the accepted
  fits in [92, 97] %;
* no wrong minimum reported as converged: an accepted fit has every
  parameter within 5 of its standard deviations of the truth;
* EHS: the true minimum (accepted, every parameter within 5 sigma) on at
  least 95 % of the seeds.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

import independent_sims as S
from idkit.identification.estimator import identify, make_dataset
from idkit.identification.logs import Log
from idkit.models import get_model

SEEDS = int(os.environ.get("IDKIT_COVERAGE_SEEDS", "40"))


def _study(fits):
    inside = total = 0
    wrong_accepted = true_min = 0
    for res, truth in fits:
        z = [abs(res.value(n) - truth[n]) / res.std[res.names.index(n)] for n in res.free]
        far = any(not np.isfinite(v) or v > 5 for v in z)
        if res.accepted:
            wrong_accepted += far
            for n in res.free:
                k = res.names.index(n)
                inside += bool(res.ci_low[k] <= truth[n] <= res.ci_high[k])
                total += 1
        true_min += res.accepted and not far
    return {"coverage": 100.0 * inside / max(total, 1), "intervals": total, "wrong_accepted": wrong_accepted,
            "true_minimum": true_min, "seeds": len(fits), "accepted": sum(r.accepted for r, _ in fits)}


@pytest.mark.slow
@pytest.mark.timeout(3600)  # 40 seeds: about 2 min on 2 cores
def test_piezo_coverage_study():
    m = get_model("piezo_boucwen", input="u")
    fits = []
    for seed in range(SEEDS):
        L = S.piezo_log(100 + seed, T=6.0, dt=2e-3, pre=0.5 + 0.05 * seed)
        ds = make_dataset(m, Log(f"piezo{seed}.csv", L["t"], {"u": L["u"], "x": L["x"]}))
        res = identify(m, ds, fixed={"M": 1.0, "n": 2.0})
        fits.append((res, S.PIEZO_TRUE))
        print(f"piezo seed {seed}: {res.solver['status']} {res.solver['iterations']} it, "
              f"{res.solver['starts_reached_best']}/{res.solver['starts_tried']} starts, {res.solver['wall_s']:.1f} s"
              + ("" if res.accepted else f"; {'; '.join(res.verdict['reasons'])}"), flush=True)
    st = _study(fits)
    print("piezo study:", st)
    assert st["wrong_accepted"] == 0
    assert 92.0 <= st["coverage"] <= 97.0


@pytest.mark.slow
@pytest.mark.timeout(7200)  # 40 seeds: about 20 min on 2 cores (10^4 samples, 12 fitted variables each)
def test_ehs_coverage_study():
    m = get_model("ehs_pump", form="physical")
    fits = []
    for seed in range(SEEDS):
        E = S.ehs_log(200 + seed)
        ds = make_dataset(m, Log(f"ehs{seed}.csv", E["t"], {k: E[k] for k in ("u", "x", "v", "P1", "P2")}))
        res = identify(m, ds)
        fits.append((res, E["params"]))
        print(f"ehs seed {seed}: {res.solver['status']} {res.solver['iterations']} it, "
              f"{res.solver['starts_reached_best']}/{res.solver['starts_tried']} starts, {res.solver['wall_s']:.1f} s"
              + ("" if res.accepted else f"; {'; '.join(res.verdict['reasons'])}"), flush=True)
    st = _study(fits)
    print("ehs study:", st)
    assert st["wrong_accepted"] == 0
    assert st["true_minimum"] >= 0.95 * st["seeds"]
    assert 92.0 <= st["coverage"] <= 97.0
