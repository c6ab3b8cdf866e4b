"""EHS (paper 004) identification: default free set, recovery, honest intervals, compiled sensitivities, 004 baseline."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from idkit.identification.logs import Log
from idkit.errors import UnidentifiableError
from idkit.identification.estimator import _covariance, default_fixed, identify, make_dataset
from idkit.identification.baseline import format_baseline, online_baseline
from idkit.models import get_model
from idkit.identification.openloop import OpenLoop, simulate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
from make_logs import EHS_NOISE, ehs_random_input  # noqa: E402

START = {"M": 12.0, "b1": 5.0, "b23": 200.0, "V10": 4.0e-4, "V20": 3.2e-4, "C_cli": 1.2e-10, "D1": 5.0e-7,
         "beta_e": 7e8}


def _ehs_log(n=2501, seed=11):
    """5 s of the bundled log's recipe (2 ms, random input, 8 substeps, the README's noise)."""
    rng = np.random.default_rng(seed)
    dt = 2e-3
    t = np.arange(n) * dt
    u = ehs_random_input(n, dt, rng)
    m = get_model("ehs_pump", form="physical")
    y, _ = simulate(m, t, u[:, None], hold="foh", substeps=8)
    cols = {"u": u}
    for j, name in enumerate(m.output_names):
        cols[name] = y[:, j] + EHS_NOISE[name] * rng.standard_normal(n)
    return m, Log("ehs_synthetic.csv", t, cols)


def test_default_fixed_is_the_identifiable_part_of_section4():
    m = get_model("ehs_pump", form="physical")
    fx = default_fixed(m)
    assert set(fx) == {"A1", "A2", "d_f", "K_dr", "C_cpil", "b4"}
    assert all(fx[k] == m.parameters[k].nominal for k in fx)
    assert default_fixed(get_model("piezo_boucwen")) == {}


def test_ehs_recovery_from_off_start_within_intervals():
    m, log = _ehs_log()
    ds = make_dataset(m, log)
    res = identify(m, ds, start=START)
    assert res.solver["status"] == "converged" and res.solver["success"]
    assert sorted(res.free) == sorted(START)
    z = []
    for n in res.free:
        k = res.names.index(n)
        true = m.parameters[n].nominal
        assert res.ci_low[k] < res.values[k] < res.ci_high[k]
        z.append(abs(res.values[k] - true) / res.std[k])
    # 8 parameters, one seed: every error within 3.5 sigma (a 95 % interval may miss one)
    assert max(z) < 3.5, dict(zip(res.free, z))
    assert abs(res.fit["rmse"]["x"] / EHS_NOISE["x"] - 1) < 0.1


def test_ehs_ten_parameters_flagged_and_undetermined_intervals_are_not_zero():
    m, log = _ehs_log(n=1501)
    ds = make_dataset(m, log)
    ten = ["M", "b1", "b23", "b4", "V10", "V20", "C_cli", "C_cpil", "D1", "beta_e"]  # Section 4's Xi_0..Xi_4
    with pytest.raises(UnidentifiableError) as ei:
        identify(m, ds, free=ten)
    assert "C_cpil" in str(ei.value) and "b23" in str(ei.value) and "b4" in str(ei.value)
    res = identify(m, ds, free=ten, allow_unidentifiable=True, max_iter=8)
    assert not res.solver["success"]
    for n in ("b23", "b4", "C_cpil"):
        k = res.names.index(n)
        # at a bound (no interval), undetermined (infinite std) or uninformative: never a tight interval
        assert math.isnan(res.std[k]) or res.std[k] > 0.5 * res.values[k], (n, res.std[k], res.values[k])


def test_covariance_reports_infinite_variance_along_null_directions():
    rng = np.random.default_rng(0)
    J = rng.standard_normal((200, 3))
    J = np.column_stack([J, J[:, 0] + J[:, 1]])  # column 3 = column 0 + column 1
    cov, und = _covariance(J, 1.0, np.zeros(4, dtype=bool))
    assert und.tolist() == [True, True, False, True]
    assert np.isinf(cov[0, 0]) and np.isfinite(cov[2, 2])
    ref = np.linalg.inv(J[:, [2]].T @ J[:, [2]])[0, 0]
    assert cov[2, 2] == pytest.approx(ref, rel=0.2)  # column 2 is (nearly) orthogonal to the rest
    Jr = J[:, :3]
    cov2, und2 = _covariance(Jr, 2.0, np.zeros(3, dtype=bool))
    np.testing.assert_allclose(cov2, 2.0 * np.linalg.inv(Jr.T @ Jr), rtol=1e-10)
    assert not und2.any()


@pytest.mark.parametrize("compile", [False, True])
def test_compiled_blocks_match_the_flat_sensitivities(compile):
    """Block-chained (compiled or not) simulation and sensitivities equal the one-graph version."""
    m = get_model("ehs_pump", form="physical")
    t = np.arange(601) * 2e-3  # 600 steps: not a multiple of the 256-sample block (padding exercised)
    u = 3.0 * np.sin(2 * np.pi * 2.0 * t)
    ol = OpenLoop(m, t, u[:, None], "foh", 2)
    p0 = m.parameters.nominal
    th = ca.SX.sym("th", 3)
    aux = ca.SX.sym("aux", len(p0))
    i_m, i_b = m.parameters.index("M"), m.parameters.index("beta_e")
    pe = [aux[i] for i in range(len(p0))]
    pe[i_m] = 10**th[0]
    pe[i_b] = 10**th[1]
    p_expr = ca.vertcat(*pe)
    x0 = ca.vertcat(0.0, 0.0, th[2], 0.0)
    thv = np.array([math.log10(9.0), math.log10(5e8), 1e3])
    fast = ol.compiled_sensitivities(th, aux, p_expr, x0, compile=compile)
    Y, dY = fast.sensitivities(thv, p0)
    ref = ol.sensitivities(th, ca.substitute(p_expr, aux, ca.DM(p0)), x0)
    Yr, dYr = (np.array(v) for v in ref(thv))
    np.testing.assert_allclose(Y, Yr, rtol=1e-10, atol=1e-12 * np.abs(Yr).max())
    np.testing.assert_allclose(dY, dYr, rtol=1e-8, atol=1e-10 * np.abs(dYr).max())
    np.testing.assert_allclose(fast.outputs(thv, p0), Yr, rtol=1e-10, atol=1e-12 * np.abs(Yr).max())


def test_online_baseline_004():
    m, log = _ehs_log(n=1001)
    ds = make_dataset(m, log)
    base = online_baseline(m, ds)
    assert set(base["estimates"]) == {"M", "b1", "b23", "b4", "V10", "V20", "C_cli", "C_cpil", "D1", "beta_e"}
    assert set(base["observer_rmse"]) == {"v", "x3"}
    assert all(math.isfinite(v) for v in base["observer_rmse"].values())
    res = identify(m, ds, free=["M", "b23", "D1", "C_cli"])  # a 2 s log identifies fewer
    base = online_baseline(m, ds, res)
    assert base["relative_to_batch"]["M"] == pytest.approx(base["estimates"]["M"] / res.value("M") - 1)
    text = format_baseline(base, res)
    assert "(28)-(31)" in text and "b4" in text and "(batch: fixed)" in text
    pm = get_model("piezo_boucwen", input="u")
    t = np.arange(200) * 1e-3
    plog = Log("p.csv", t, {"u": np.sin(t), "x": np.zeros(200)})
    assert online_baseline(pm, make_dataset(pm, plog)) is None
