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
