"""Closed-loop identification with a known controller (issue 20): reference in, plant output and actuator out.

The log is made by scipy (``solve_ivp``, DOP853, rtol 1e-10) integrating the
loop of a servo ``pos' = vel, J vel' = u - b vel`` under a PD law
``u = kp (r - pos) - kd vel`` tracking a staircase reference, written here
without idkit; the fit must recover ``J`` and ``b`` within their intervals.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from idkit.cli.main import main

J_TRUE, B_TRUE, KP, KD = 0.05, 0.2, 2.0, 0.3
DT, N = 0.01, 1500

PLANT = '''
from idkit.model import ModelBuilder


def build():
    b = ModelBuilder("servo")
    pos = b.state("pos", unit="m")
    vel = b.state("vel", unit="m/s")
    u = b.input("u", unit="N")
    J = b.parameter("J", 0.08, lower=1e-4, upper=10.0, scale="log", unit="kg")
    f = b.parameter("b", 0.1, lower=1e-4, upper=10.0, scale="log", unit="N s/m")
    b.ode("pos", vel)
    b.ode("vel", (u - f * vel) / J)
    b.output("y", pos, unit="m")
    return b.build()
'''

CONTROLLER = '''
from idkit.controller import ControllerBuilder


def controller(plant):
    c = ControllerBuilder("pd", plant)
    kp = c.gain("kp", 1.0)
    kd = c.gain("kd", 0.1)
    r, = c.reference("r", derivatives=0)
    c.law("u", kp * (r - plant.state("pos")) - kd * plant.state("vel"))
    return c.build()
'''


def _loop_log(seed: int):
    rng = np.random.default_rng(seed)
    t = np.arange(N) * DT
    r = np.repeat(rng.uniform(-1.0, 1.0, N // 100 + 1), 100)[:N]
    s = np.array([0.0, 0.0])
    X = np.empty((N, 2))
    for j0 in range(0, N, 100):  # the reference is held over each block of 100 samples
        j1 = min(j0 + 100, N)

        def rhs(_t, z, rj=r[j0]):
            u = KP * (rj - z[0]) - KD * z[1]
            return [z[1], (u - B_TRUE * z[1]) / J_TRUE]

        te = t[j0:j1 + 1] if j1 < N else t[j0:j1]
        sol = solve_ivp(rhs, (te[0], te[-1]), s, method="DOP853", rtol=1e-11, atol=1e-13, t_eval=te)
        X[j0:j1] = sol.y[:, :j1 - j0].T
        s = sol.y[:, -1]
    u = KP * (r - X[:, 0]) - KD * X[:, 1]
    noise = np.random.default_rng(100 + seed)
    y = X[:, 0] + 1e-4 * noise.standard_normal(N)
    um = u + 1e-3 * noise.standard_normal(N)
    return t, r, y, um


@pytest.fixture()
def files(tmp_path):
    (tmp_path / "servo.py").write_text(PLANT)
    (tmp_path / "pd.py").write_text(CONTROLLER)
    logs = []
    for seed in (0, 1):
        t, r, y, u = _loop_log(seed)
        p = tmp_path / f"loop{seed}.csv"
        p.write_text("t,r,y,u\n" + "".join(f"{a:.17g},{b:.17g},{c:.17g},{d:.17g}\n" for a, b, c, d in zip(t, r, y, u)))
        logs.append(p)
    return tmp_path, logs


def test_closed_loop_fit_recovers_the_plant(files, capsys):
    tmp, (log, val) = files
    out = tmp / "r.json"
    args = ["identify", "--model", str(tmp / "servo.py"), "--data", str(log), "--controller", str(tmp / "pd.py"),
            "--gains", f"kp={KP}", "--gains", f"kd={KD}", "--hold", "zoh", "--starts", "2", "--out", str(out)]
    assert main(args) == 0, capsys.readouterr().err
    doc = json.loads(out.read_text())
    assert doc["model"] == "servo" and doc["info"]["closed_loop"]["gains"] == {"kp": KP, "kd": KD}
    assert set(doc["fit"]["rmse"]) == {"y", "u"}  # the actuator signal is fitted as well
    for n, v in (("J", J_TRUE), ("b", B_TRUE)):
        e = doc["parameters"][n]
        assert abs(e["value"] - v) < 4 * e["std"], (n, e)
        assert e["ci95"][0] <= v <= e["ci95"][1] or abs(e["value"] - v) < 3 * e["std"]
    # the identified plant predicts another closed-loop log at the noise level
    pred = tmp / "p.json"
    assert main(["predict", "--model", str(tmp / "servo.py"), "--params", str(out), "--data", str(val),
                 "--controller", str(tmp / "pd.py"), "--gains", f"kp={KP}", "--gains", f"kd={KD}", "--hold", "zoh",
                 "--out", str(pred)]) == 0
    p = json.loads(pred.read_text())
    assert p["rmse"]["y"] < 2e-4 and p["rmse"]["u"] < 2e-3


def test_controller_file_errors_are_one_line(files, capsys):
    tmp, (log, _) = files
    base = ["identify", "--model", str(tmp / "servo.py"), "--data", str(log), "--hold", "zoh"]
    assert main(base + ["--gains", "kp=1"]) == 2
    assert "--gains needs --controller" in capsys.readouterr().err
    assert main(base + ["--controller", str(tmp / "pd.py"), "--gains", "kq=1"]) == 2
    assert "no gain 'kq'" in capsys.readouterr().err


def _integrator_model():
    from idkit.model import ModelBuilder

    b = ModelBuilder("slow_plant")
    x = b.state("x")
    u = b.input("u")
    a = b.parameter("a", 0.5, lower=-10, upper=10)
    k = b.parameter("k", 1.0, lower=-10, upper=10)
    b.ode("x", a * x + k * u)
    b.output("y", x)
    return b.build()


@pytest.mark.slow
def test_prediction_error_method_survives_process_noise():
    """``x' = a x + k u`` with a random-walk process disturbance: the K-step-ahead fit covers the truth.

    The log is the exact zero-order-hold recursion plus process noise (3e-3 per
    sample) and measurement noise (1e-3); a simulation over the whole log drifts
    with the disturbance, the 20-step-ahead prediction does not.
    """
    import math

    from idkit.errors import DataError
    from idkit.identification.estimator import identify, make_dataset
    from idkit.identification.logs import Log

    m = _integrator_model()
    A, K, n, dt = -0.5, 1.5, 1000, 0.01
    zs = []
    for seed in range(3):
        rng = np.random.default_rng(seed)
        u = np.repeat(rng.choice([-1.0, 1.0], n // 20), 20)
        e = math.exp(A * dt)
        x = np.empty(n)
        x[0] = 0.1
        for j in range(n - 1):
            x[j + 1] = e * x[j] + K / A * (e - 1) * u[j] + 3e-3 * rng.standard_normal()
        log = Log("pn.csv", np.arange(n) * dt, {"u": u, "y": x + 1e-3 * rng.standard_normal(n)})
        res = identify(m, make_dataset(m, log, hold="zoh"), method="prediction", horizon=20, starts=1, workers=1)
        assert res.info["prediction"]["segments"] == 49 and "20-step-ahead" in res.solver["method"]
        zs += [(res.value("a") - A) / res.std[0], (res.value("k") - K) / res.std[1]]
    assert max(abs(z) for z in zs) < 3.0, zs


def test_prediction_method_options_are_checked():
    from idkit.errors import DataError
    from idkit.identification.estimator import identify, make_dataset
    from idkit.identification.logs import Log
    from idkit.identification.segments import segment_datasets

    m = _integrator_model()
    t = np.arange(100) * 0.01
    d = make_dataset(m, Log("s.csv", t, {"u": np.sin(t), "y": np.cos(t)}), hold="foh")
    with pytest.raises(DataError, match="needs a horizon"):
        identify(m, d, method="prediction")
    with pytest.raises(DataError, match="needs a horizon"):
        identify(m, d, horizon=10)
    with pytest.raises(DataError, match="must be an integer >= 2"):
        identify(m, d, method="prediction", horizon=1)
    segs = segment_datasets([d], 30)
    assert [s.time.size for s in segs] == [31, 31, 31]  # samples 1-31, 31-61, 61-91 (the end sample shared)
    assert segs[1].time[0] == segs[0].time[-1] and segs[0].noise_hint is not None
