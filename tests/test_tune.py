"""idkit tune (issue 18) against things tune did not make.

* Known optimum: two copies of a linear plant (tests/tune_lqr_scenario.py) under one state feedback,
  cost ``int x'Qx + r u^2 dt`` from two initial states: the minimiser over static gains is the LQR
  gain of ``scipy.linalg.solve_continuous_are``; its cost is ``trace(P_K)`` from
  ``scipy.linalg.solve_continuous_lyapunov`` (no simulation at all).
* The exact gradient against differences of the compiled simulator.
* Never worse than the start, by that analytic cost; the certificate verifies (``idkit.verify``);
  same seed, same result; bad input exits 2 with one line; infeasible and out-of-budget exit 1.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sl

from idkit.cli.main import main as cli
from tune_lqr_scenario import DESIGN_TEMPLATE

SCENARIO = Path(__file__).with_name("tune_lqr_scenario.py").resolve()
A = np.array([[0.0, 1.0], [2.0, -1.0]])
B = np.array([[0.0], [1.0]])
Q = np.diag([1.0, 0.5])
R = np.array([[0.2]])



def _design(tmp_path: Path, *, seed: int = 3, evals: int = 300, budget: float = 300.0, extra: str = "",
            head: str = "t_final = 12.0\ndt = 1e-3\n") -> Path:
    p = tmp_path / "lqr.toml"
    p.write_text(DESIGN_TEMPLATE.format(scenario=SCENARIO, head=head + extra, seed=seed, evals=evals, budget=budget))
    return p


def analytic_cost(k: np.ndarray) -> float:
    """``trace(P)`` of ``(A - BK)'P + P(A - BK) + Q + K'RK = 0``: the summed cost from (1, 0) and (0, 1)."""
    K = np.atleast_2d(k)
    Acl = A - B @ K
    assert np.max(np.linalg.eigvals(Acl).real) < 0
    P = sl.solve_continuous_lyapunov(Acl.T, -(Q + K.T @ R @ K))
    return float(np.trace(P))


@pytest.fixture(scope="module")
def tuned(tmp_path_factory: pytest.TempPathFactory):
    import idkit

    d = tmp_path_factory.mktemp("lqr")
    design = _design(d)
    return idkit.tune(design, out=d / "out", plots=False), d


def _check_lqr(res) -> None:
    P = sl.solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P).ravel()
    got = np.array([res.gains["k1"], res.gains["k2"]])
    assert np.all(np.abs(got - K) <= 0.01 * np.abs(K)), (got, K)
    assert res.ok and res.certified and res.feasible
    # the reported objective (a fresh re-simulation) is the analytic cost, up to the rectangle rule's O(dt)
    assert res.tuned["objective"] == pytest.approx(analytic_cost(got), rel=3e-3)


def test_recovers_lqr_gain_gradient(tuned) -> None:
    res, _ = tuned
    assert res.method == "gradient" and res.method_reason.startswith("auto: gradient")
    _check_lqr(res)


@pytest.mark.slow
def test_recovers_lqr_gain_cmaes(tmp_path: Path) -> None:
    import idkit

    res = idkit.tune(_design(tmp_path), method="cmaes", plots=False)
    assert res.method == "cmaes"
    _check_lqr(res)


def test_sensitivities_match_differences_of_the_simulator(tmp_path: Path) -> None:
    """The exact gradient (forward sensitivities) against central differences of the compiled simulator."""
    from idkit.tuning.evaluate import Evaluator
    from idkit.tuning.gradient import Sensitivity
    from idkit.tuning.prepare import prepare

    prep = prepare(str(_design(tmp_path, head="t_final = 4.0\ndt = 1e-3\n")))
    ev = Evaluator(prep.run, prep.spec, prep.samples, None)
    sens = Sensitivity(ev.aug, prep.spec, prep.samples)
    g = np.array([5.5, 3.1])
    out = sens.evaluate(g)
    assert out["objective"] == pytest.approx(float(ev.evaluate(g[None, :]).objective[0]), rel=1e-12)
    for j in range(2):
        h = 1e-5 * g[j]
        e = np.eye(2)[j] * h
        fd = (ev.evaluate((g + e)[None, :]).objective[0] - ev.evaluate((g - e)[None, :]).objective[0]) / (2 * h)
        assert out["gradient"][j] == pytest.approx(fd, rel=1e-5, abs=1e-9)


def test_never_worse_than_start(tuned) -> None:
    res, _ = tuned
    start = np.array([res.start["gains"]["k1"], res.start["gains"]["k2"]])
    got = np.array([res.gains["k1"], res.gains["k2"]])
    assert analytic_cost(got) < analytic_cost(start)
    assert res.tuned["objective"] <= res.start["objective"]


def test_certificate_verifies_and_files(tuned) -> None:
    import idkit

    res, d = tuned
    out = d / "out"
    assert sorted(p.name for p in out.iterdir()) == ["cert.json", "design.toml", "gains.toml", "summary.json"]
    assert idkit.verify(out / "cert.json", design=out / "design.toml") == []
    summ = json.loads((out / "summary.json").read_text())
    assert summ["certified"] is True and summ["status"] in ("converged", "max_evaluations")
    box = summ["certificate"]["box"]
    assert box["k1"][0] <= res.gains["k1"] <= box["k1"][1]
    assert "k1 =" in (out / "gains.toml").read_text()


def test_same_seed_same_result(tmp_path: Path) -> None:
    import idkit

    a = idkit.tune(_design(tmp_path, evals=20), method="cmaes", plots=False)
    b = idkit.tune(_design(tmp_path, evals=20), method="cmaes", plots=False)
    assert a.gains == b.gains and a.record.history[-1]["evaluations"] == b.record.history[-1]["evaluations"]


@pytest.mark.parametrize("table, key", [
    ("[tune.gains]\nk9 = [1.0, 2.0]\n", "tune.gains.k9"),
    ("[tune.objective]\nsettle = { x1a = 1.0 }\n", "tune.objective.settle"),
    ("[tune.objective]\nise = { nope = 1.0 }\n", "tune.objective.ise.nope"),
])
def test_bad_names_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], table: str, key: str) -> None:
    p = tmp_path / "bad.toml"
    base = ('[tune.gains]\nk1 = [2.5, 40.0]\n' if "tune.gains" not in table else "") + (
        '[tune.objective]\nise = { x1a = 1.0 }\n' if "tune.objective" not in table else "")
    p.write_text(f'scenario = "{SCENARIO}"\n' + base + table)
    assert cli(["tune", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0]
    assert not (tmp_path / "o").exists()


def test_no_tunable_gains_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "none.toml"
    p.write_text(f'scenario = "{SCENARIO}"\n[tune]\nseed = 1\n[tune.objective]\nise = {{ x1a = 1.0 }}\n')
    assert cli(["tune", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "no tunable gains" in capsys.readouterr().err


def test_infeasible_exit_1_names_binding(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # |ua| <= 1 from x(0) = (1, 0) needs k1 <= 1, stability needs k1 > a1 = 2
    p = _design(tmp_path, evals=12, extra="u_limit = 1.0\n")
    assert cli(["tune", str(p), "--out", str(tmp_path / "o"), "--no-plots", "--method", "cmaes"]) == 1
    out = capsys.readouterr().out
    assert "INFEASIBLE" in out
    summ = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summ["feasible"] is False
    assert "ua" in summ["tuned"]["binding"]["name"] or "rh.c0" in summ["tuned"]["binding"]["name"]


def test_budget_exhausted_exit_1(tmp_path: Path) -> None:
    import idkit

    res = idkit.tune(_design(tmp_path, budget=1e-6), method="cmaes", plots=False)
    assert res.status == "budget" and res.exit_code == 1
    assert res.record.evaluations >= 1 and math.isfinite(res.tuned["objective"])


def test_gradient_with_an_active_constraint(tmp_path: Path) -> None:
    """|ua| <= 4.5 from x(0) = (1, 0) caps k1 at 4.5 (u(0) = -k1): the optimum is k1 = 4.5 and the k2 that
    minimises the analytic cost there (scipy's bounded scalar minimiser)."""
    import idkit
    from scipy.optimize import minimize_scalar

    res = idkit.tune(_design(tmp_path, extra="u_limit = 4.5\n"), method="gradient", plots=False)
    ref = minimize_scalar(lambda k2: analytic_cost(np.array([4.5, k2])), bounds=(0.5, 40.0), method="bounded",
                          options={"xatol": 1e-9})
    assert res.feasible and res.certified
    assert res.gains["k1"] == pytest.approx(4.5, rel=2e-3)
    assert res.gains["k2"] == pytest.approx(ref.x, rel=1e-2)
    assert res.tuned["constraints"]["|ua| <= 4.5"]["nominal"] == pytest.approx(0.0, abs=2e-3)
