"""Experiment design (issue 19): the information against the identification's own Jacobian, exact gradients
against finite differences, bad input, the structural symmetry of the piezo, and a small design checked by
identifying on a log of the designed input simulated by the independent scipy simulator."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from idkit.experiment.criteria import criterion
from idkit.experiment.fisher import FisherEngine
from idkit.identification.estimator import Dataset, identify
from idkit.identification.initial import InitialState
from idkit.identification.problem import ExperimentProblem
from idkit.models import get_model
from independent_sims import piezo_log

PIEZO_FREE = ["D", "F", "mu1", "mu2", "beta", "chi", "n"]


def _piezo_input(t: np.ndarray, T: float) -> np.ndarray:
    rng = np.random.default_rng(3)
    k = np.arange(1, 8)
    return 0.4 * np.cos(2 * np.pi * np.outer(t, k) / T + rng.uniform(0, 2 * np.pi, k.size)).sum(axis=1)


@pytest.mark.parametrize("hold", ["foh", "bandlimited"])
def test_information_is_the_identification_gauss_newton_matrix_and_its_gradient_is_exact(hold: str) -> None:
    m = get_model("piezo_boucwen", input="u")
    T, dt = 1.0, 2e-3
    t = np.arange(int(round(T / dt))) * dt
    u = _piezo_input(t, T)
    p, x0 = m.parameters.nominal.copy(), np.zeros(3)
    eng = FisherEngine(m, t, hold, 2, PIEZO_FREE, np.ones(3, bool), ["x"], np.array([5e-3]))
    fw = eng.forward(u, p, x0)
    ds = Dataset("mem", t, u[:, None], {"x": fw["X"][:, 0]}, hold, "user")
    prob = ExperimentProblem(m, ds, PIEZO_FREE, {"M": 1.0}, 2, InitialState(x0, np.ones(3, bool), ["t"] * 3),
                             np.array([1 / 5e-3]))
    _, J = prob.eval(prob.theta0({}), True)
    assert np.max(np.abs(fw["F"] - J.T @ J)) <= 1e-9 * np.max(np.abs(J.T @ J))
    # gradient of log det F + a state functional against central differences along a smooth direction
    GX = np.zeros((t.size, 3))
    GX[:, 0] = np.sin(3 * t)
    g = eng.gradient(fw, np.linalg.inv(fw["F"]), GX)
    gs = eng.state_gradient(fw, GX)
    d = np.cos(2 * np.pi * 2 * t / T + 0.3)

    def obj(v: np.ndarray, with_f: bool = True) -> float:
        f = eng.forward(v, p, x0)
        return (np.linalg.slogdet(f["F"])[1] if with_f else 0.0) + float(np.sum(GX * f["X"]))

    h = 1e-5
    fd = (obj(u + h * d) - obj(u - h * d)) / (2 * h)
    fds = (obj(u + h * d, False) - obj(u - h * d, False)) / (2 * h)
    assert g @ d == pytest.approx(fd, rel=1e-5)
    assert gs @ d == pytest.approx(fds, rel=1e-5)


@pytest.mark.parametrize("kind", ["D", "A", "E"])
def test_criterion_gradients_match_finite_differences(kind: str) -> None:
    rng = np.random.default_rng(1)
    Q = rng.standard_normal((6, 6))
    F = Q @ Q.T + 0.5 * np.eye(6)
    v, G = criterion(F, 4, kind)
    E = rng.standard_normal((6, 6))
    E = E + E.T
    h = 1e-6
    fd = (criterion(F + h * E, 4, kind)[0] - criterion(F - h * E, 4, kind)[0]) / (2 * h)
    assert np.sum(G * E) == pytest.approx(fd, rel=1e-5, abs=1e-9)
    C = np.linalg.inv(F)[:4, :4]
    exact = {"D": np.linalg.slogdet(C)[1], "A": np.log(np.trace(C))}
    if kind in exact:
        assert v == pytest.approx(exact[kind], rel=1e-10)
    else:  # smooth bound of log lambda_max(C), tight to log(4)/8
        lmax = np.log(np.max(np.linalg.eigvalsh(C)))
        assert lmax <= v <= lmax + np.log(4) / 8 + 1e-12


def _cli(*args: str, tmp=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "idkit", "design-experiment", *args], capture_output=True, text=True,
                          timeout=900)


PIEZO = ["--model", "piezo_boucwen", "--option", "input=u", "--noise", "x=5e-3"]


@pytest.mark.parametrize("extra,needle", [
    (["--fix", "M=1", "--duration", "4", "--dt", "0.004", "--u-min", "2", "--u-max", "-2"], "infeasible limits"),
    (["--fix", "M=1", "--duration", "0.5", "--dt", "0.004", "--u-min", "-2", "--u-max", "2"], "slowest time constant"),
    (["--fix", "Q=1", "--duration", "4", "--dt", "0.004", "--u-min", "-2", "--u-max", "2"], "Q"),
    (["--fix", "M=1", "--state-limit", "nope=0:1", "--duration", "4", "--dt", "0.004", "--u-min", "-2", "--u-max", "2"],
     "no state 'nope'"),
    (["--fix", "M=1", "--noise", "y=1", "--duration", "4", "--dt", "0.004", "--u-min", "-2", "--u-max", "2"],
     "no output 'y'"),
    (["--fix", "M=1", "--state-limit", "x1=0.5:1", "--duration", "4", "--dt", "0.004", "--u-min", "-2", "--u-max", "2"],
     "infeasible limits"),
    ([*[f"--fix={n}=1" for n in ["M", "D", "F", "mu1", "mu2", "beta", "chi", "n"]], "--duration", "4", "--dt",
      "0.004", "--u-min", "-2", "--u-max", "2"], "no free parameter"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, extra, needle) -> None:
    r = _cli(*PIEZO, *extra, "--out", str(tmp_path / "o"))
    assert r.returncode == 2, r.stderr
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.slow  # compiles the 8-parameter information blocks on a cold cache (about a minute)
def test_piezo_scale_symmetry_is_named_not_reported_as_a_huge_sd(tmp_path) -> None:
    r = _cli(*PIEZO, "--duration", "4", "--dt", "0.004", "--u-min", "-2", "--u-max", "2", "--out", str(tmp_path / "o"),
             "--no-progress")
    assert r.returncode == 3, r.stderr
    line = r.stderr.strip().splitlines()[-1]
    for n in ("M", "D", "F", "mu1", "mu2"):
        assert f" {n}" in line or f"{n}," in line
    assert "fix one" in line and "beta" not in line.split("(")[0]
    assert not (tmp_path / "o").exists()


def _bandlimited(t_s: np.ndarray, u_s: np.ndarray):
    """Periodic trigonometric interpolation of the samples (written here, not idkit's), with its derivative."""
    n = u_s.size
    T = n * (t_s[1] - t_s[0])
    X = np.fft.rfft(u_s) / n
    k = np.arange(X.size)
    c = np.where((k == 0) | ((n % 2 == 0) & (k == n // 2)), 1.0, 2.0)
    w = 2 * np.pi * k / T

    def u(t):
        return np.real(np.exp(1j * np.multiply.outer(t, w)) @ (c * X))

    def ud(t):
        return np.real((1j * w * np.exp(1j * np.multiply.outer(t, w))) @ (c * X))

    return u, ud


@pytest.mark.slow  # a whole design and an identification (minutes on a cold compile cache)
def test_small_piezo_design_predicts_the_identified_sd_on_an_independent_log(tmp_path) -> None:
    import idkit

    out = tmp_path / "d"
    res = idkit.design_experiment("piezo_boucwen", options={"input": "u"}, fixed={"M": 1.0}, noise={"x": 5e-3},
                                  duration=6.0, dt=0.002, u_min=-2.5, u_max=2.5, rate_max=40.0, max_iter=25, out=out)
    doc = json.loads((out / "design.json").read_text())
    assert sorted(p.name for p in out.iterdir()) == ["design.json", "design.png", "input.csv"]
    df = res.to_pandas()
    assert list(df.index) == PIEZO_FREE and np.allclose(df["sd_designed"], [doc["designed"]["predicted_sd"][n]
                                                                            for n in PIEZO_FREE])
    assert "improvement" in res.summary() and "<table" in res._repr_html_()
    assert len(res.plot().axes) == 2 + 3  # input, the three states, the sd bars
    data = np.loadtxt(out / "input.csv", delimiter=",", skiprows=1)
    t_s, u_s = data[:, 0], data[:, 1]
    assert np.all(np.abs(u_s) <= 2.5 + 1e-9)
    u, ud = _bandlimited(t_s, u_s)
    tf = np.linspace(0, t_s[-1], 20001)
    assert np.max(np.abs(ud(tf))) <= 40 * (1 + 1e-6)  # the rate limit holds between the samples too
    assert doc["improved"] and doc["predicted_improvement"]["random-phase multisine"] > 1.0
    log = piezo_log(0, T=6.0, dt=0.002, pre=0.0, inputs=(u, ud))
    m = get_model("piezo_boucwen", input="u")
    ds = Dataset("sim", log["t"], log["u"][:, None], {"x": log["x"]}, doc["designed"]["hold"], "user")
    res = identify(m, ds, fixed={"M": 1.0}, noise={"x": 5e-3}, starts=1)
    pred = doc["designed"]["predicted_sd"]
    got = {n: res.std[res.names.index(n)] for n in PIEZO_FREE}
    ratio = np.array([got[n] / pred[n] for n in PIEZO_FREE])
    assert np.all(np.abs(np.log(ratio)) < np.log(1.25)), dict(zip(PIEZO_FREE, ratio))


@pytest.mark.slow  # baselines and information matrices of a 4 s record (compiles on a cold cache)
def test_a_design_that_does_not_beat_the_baselines_is_refused_with_exit_1(tmp_path) -> None:
    # no IPOPT iteration: the design stays at its start, the baseline multisine shrunk by 3 %, which has a
    # worse D criterion than the baseline itself
    r = _cli(*PIEZO, "--fix", "M=1", "--duration", "4", "--dt", "0.004", "--u-min", "-2.5", "--u-max", "2.5",
             "--max-iter", "0", "--no-progress", "--out", str(tmp_path / "o"))
    assert r.returncode == 1, r.stderr
    assert "does not improve on the baselines" in r.stderr and "nothing written" in r.stderr
    assert "NOT improved" in r.stdout
    assert not (tmp_path / "o").exists()
