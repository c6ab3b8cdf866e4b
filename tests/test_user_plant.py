"""The worked example end to end, from a folder outside the repository, through the CLI only.

plant file -> identify from a CSV log made by an independent scipy script -> generic LQR and PID
designs -> certify -> simulate at the identified parameters and at the corners of their 95 %
intervals.  No idkit source is touched; the checks compare with the scipy script's true values,
an LQR gain from scipy's own Riccati solver on a hand-derived linearisation, and a scipy
simulation of the same nonlinear closed loop.
"""
from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import solve_continuous_are

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "dc_motor"


def idkit(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """Run ``idkit ARGS`` as a user would, in ``cwd``."""
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "idkit", *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=600)


def _truth() -> tuple[dict[str, float], float]:
    spec = importlib.util.spec_from_file_location("make_dc_motor_log", ROOT / "scripts" / "make_dc_motor_log.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return dict(mod.TRUE), float(mod.W_S)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """A user's folder outside the repository with the plant file, the designs and the log."""
    d = tmp_path_factory.mktemp("my_rig")
    assert ROOT not in d.parents
    shutil.copy(EXAMPLE / "dc_motor.py", d / "dc_motor.py")
    shutil.copy(EXAMPLE / "motor_lqr.toml", d / "motor_lqr.toml")
    shutil.copy(EXAMPLE / "motor_pid.toml", d / "motor_pid.toml")
    (d / "logs").mkdir()
    shutil.copy(ROOT / "data" / "dc_motor_id.csv", d / "logs" / "run1.csv")
    return d


@pytest.fixture(scope="module")
def identified(workdir):
    p = idkit("identify", "--model", "dc_motor.py", "--data", "logs/run1.csv", "--fix", "R=2.0", "--fix", "L=0.05",
              "--hold", "zoh", "--out", "result.json", cwd=workdir)
    assert p.returncode == 0, p.stderr
    return json.loads((workdir / "result.json").read_text())


def test_identify_recovers_the_scipy_truth(identified):
    true, _ = _truth()
    assert identified["model"] == "dc_motor"
    assert identified["solver"]["success"] is True
    for n in ("K", "J", "b", "Tc"):
        e = identified["parameters"][n]
        lo, hi = e["ci95"]
        assert lo <= true[n] <= hi, (n, e, true[n])
        assert abs(e["value"] - true[n]) <= 0.01 * true[n]
    # residuals at the noise level of the script (0.01 A, 0.05 rad/s)
    assert identified["fit"]["rmse"]["current"] == pytest.approx(0.01, rel=0.05)
    assert identified["fit"]["rmse"]["speed"] == pytest.approx(0.05, rel=0.05)


def _hand_linearisation(v: dict[str, float], w_s: float, omega: float):
    """Linearisation of the motor with integral state, derived by hand (not by idkit)."""
    R, L, K, J, b, Tc = (v[k] for k in ("R", "L", "K", "J", "b", "Tc"))
    beff = b + Tc / w_s / np.cosh(omega / w_s) ** 2
    A = np.array([[-R / L, -K / L, 0.0], [K / J, -beff / J, 0.0], [0.0, 1.0, 0.0]])
    B = np.array([[1.0 / L], [0.0], [0.0]])
    i_op = (b * omega + Tc * np.tanh(omega / w_s)) / K
    return A, B, i_op, R * i_op + K * omega


def test_certify_lqr_matches_scipy_and_verifies(workdir, identified):
    _, w_s = _truth()
    cert_path = workdir / "lqr.cert.json"
    p = idkit("certify", "motor_lqr.toml", "--params", "result.json", "--out", str(cert_path), "--no-lmi", cwd=workdir)
    assert p.returncode == 0, p.stdout + p.stderr
    assert idkit("verify", str(cert_path), "--design", "motor_lqr.toml", "--params", "result.json",
                 cwd=workdir).returncode == 0
    cert = json.loads(cert_path.read_text())
    assert cert["verdict"] == "certified"
    vals = {k: e["value"] for k, e in identified["parameters"].items()}
    A, B, i_op, V_op = _hand_linearisation(vals, w_s, 30.0)
    assert cert["extra"]["x_op"] == pytest.approx([i_op, 30.0], rel=1e-9)
    assert cert["extra"]["u_op"] == pytest.approx([V_op], rel=1e-9)
    Q, R = np.diag([0.1, 1.0, 400.0]), np.array([[0.05]])
    P = solve_continuous_are(A, B, Q, R)
    K_ref = np.linalg.solve(R, B.T @ P)
    assert np.allclose(cert["extra"]["K"], K_ref, rtol=1e-6, atol=0)
    eq = {r["equation"]: r for r in cert["riccati"]}
    assert eq["lqr"]["exact"]["P_positive_definite"] and eq["lqr"]["gain_closed_loop"]["hurwitz"]
    assert eq["closed_loop"]["gain_closed_loop"]["hurwitz"]
    # the implemented closed loop is A - B K of the design (states i, omega, z)
    assert np.allclose(np.array(cert["extra"]["A_cl"]), A - B @ K_ref, rtol=1e-6, atol=1e-8)
    corners = [k for k in eq if k.startswith("closed_loop_corner")]
    assert len(corners) == 16 and all(eq[k]["gain_closed_loop"]["hurwitz"] for k in corners)
    # a corrupted closed-loop claim no longer verifies
    bad = json.loads(cert_path.read_text())
    bad["riccati"][0]["gain_closed_loop"]["data"][0][0] = "1000"
    assert idkit("verify", str(_write(workdir / "bad.cert.json", bad)), "--design", "motor_lqr.toml", "--params",
                 "result.json", cwd=workdir).returncode == 1


def _write(path: Path, data: dict) -> Path:
    path.write_text(json.dumps(data))
    return path


@pytest.mark.slow  # the PID assembly is also checked in process by tests/test_userfiles.py
def test_certify_pid_closed_loop_matches_hand_assembly(workdir, identified):
    _, w_s = _truth()
    cert_path = workdir / "pid.cert.json"
    p = idkit("certify", str(workdir / "motor_pid.toml"), "--out", str(cert_path), "--no-lmi", cwd=ROOT.parent)
    assert p.returncode == 0, p.stdout + p.stderr
    cert = json.loads(cert_path.read_text())
    v = {k: e["value"] for k, e in identified["parameters"].items()}
    R, L, K, J, b, Tc = (v[k] for k in ("R", "L", "K", "J", "b", "Tc"))
    beff = b + Tc / w_s / np.cosh(30.0 / w_s) ** 2
    kp, ki, kd, tf = 0.5, 5.0, 0.002, 0.005
    dV = np.array([0.0, -kp - kd / tf, 1.0, kd / tf])  # dV/d(i, omega, I, y_f), unsaturated
    A = np.zeros((4, 4))
    A[0] = (dV - np.array([R, K, 0, 0])) / L
    A[1] = np.array([K, -beff, 0, 0]) / J
    A[2] = [0.0, -ki, 0.0, 0.0]
    A[3] = [0.0, 1 / tf, 0.0, -1 / tf]
    assert np.allclose(np.array(cert["extra"]["A_cl"]), A, rtol=1e-9, atol=1e-9)
    assert cert["verdict"] == "certified" and np.all(np.linalg.eigvals(A).real < 0)


def _scipy_closed_loop(v, w_s, K_gain, x_op, V_op, tt, t_end, r0, r1, t_step):
    """The LQR speed loop with saturation and back-calculation, simulated by scipy on its own."""
    R, L, Km, J, b, Tc = (v[k] for k in ("R", "L", "K", "J", "b", "Tc"))
    kx, kz = K_gain[0][:2], K_gain[0][2]

    def rhs(t, s, r):
        i, w, z = s
        vv = V_op - kx[0] * (i - x_op[0]) - kx[1] * (w - x_op[1]) - kz * z
        u = min(max(vv, -24.0), 24.0)
        return [(u - R * i - Km * w) / L, (Km * i - b * w - Tc * np.tanh(w / w_s)) / J,
                (w - r) - (u - vv) / (kz * tt)]

    s1 = solve_ivp(rhs, (0, t_step), [x_op[0], x_op[1], 0.0], args=(r0,), method="DOP853", rtol=1e-11,
                   atol=1e-11, dense_output=True)
    s2 = solve_ivp(rhs, (t_step, t_end), s1.y[:, -1], args=(r1,), method="DOP853", rtol=1e-11, atol=1e-11,
                   dense_output=True)
    return lambda t: s1.sol(t) if t <= t_step else s2.sol(t)


def test_simulate_at_identified_values_and_interval_corners(workdir, identified):
    _, w_s = _truth()
    out = workdir / "sim"
    p = idkit("simulate", "motor_lqr.toml", "--params", "result.json", "--param-corners", "--out", "sim",
              "--no-plots", cwd=workdir)
    assert p.returncode == 0, p.stdout + p.stderr
    met = json.loads((out / "metrics.json").read_text())["runs"]
    assert len(met) == 1 + 16
    for label, m in met.items():
        assert m["finite"] and not any(c["violated"] for c in m["constraints"]), label
        assert m["tracking_max_after_transient"]["e"] < 0.05, label  # integral action: 40 rad/s reached
    import pandas as pd

    traj = pd.read_csv(out / "trajectory.csv")  # the first run (lqr)
    v = {k: e["value"] for k, e in identified["parameters"].items()}
    A, B, i_op, V_op = _hand_linearisation(v, w_s, 30.0)
    R = np.array([[0.05]])
    K_ref = np.linalg.solve(R, B.T @ solve_continuous_are(A, B, np.diag([0.1, 1.0, 400.0]), R))
    ref = _scipy_closed_loop(v, w_s, K_ref, [i_op, 30.0], V_op, 0.05, 1.5, 30.0, 40.0, 0.2)
    assert float(traj["V"].max()) < 24.0  # unsaturated here; the saturated case is tested below
    for t in (0.1, 0.25, 0.4, 0.8, 1.4):
        k = int(np.argmin(np.abs(traj["t"].to_numpy() - t)))
        tk = float(traj["t"].iloc[k])
        assert traj["omega"].iloc[k] == pytest.approx(ref(tk)[1], abs=2e-3), t
        assert traj["i"].iloc[k] == pytest.approx(ref(tk)[0], abs=2e-3), t


@pytest.mark.slow
def test_saturated_step_with_anti_windup_matches_scipy(workdir, identified):
    """A 30 -> 80 rad/s step drives V into its 24 V limit: saturation and back-calculation against scipy."""
    import pandas as pd

    _, w_s = _truth()
    p = idkit("simulate", "motor_lqr.toml", "--set", "reference.amplitude=50.0", "--set", "constraints=[]", "--out", "sim_sat", "--no-plots",
              cwd=workdir)
    assert p.returncode == 0, p.stdout + p.stderr
    traj = pd.read_csv(workdir / "sim_sat" / "trajectory.csv")  # the first run (lqr)
    assert float(traj["V"].max()) == pytest.approx(24.0, abs=1e-9)  # the limit is reached
    v = {k: e["value"] for k, e in identified["parameters"].items()}
    A, B, i_op, V_op = _hand_linearisation(v, w_s, 30.0)
    R = np.array([[0.05]])
    K_ref = np.linalg.solve(R, B.T @ solve_continuous_are(A, B, np.diag([0.1, 1.0, 400.0]), R))
    ref = _scipy_closed_loop(v, w_s, K_ref, [i_op, 30.0], V_op, 0.05, 1.5, 30.0, 80.0, 0.2)
    for t in (0.25, 0.3, 0.5, 0.8, 1.4):
        k = int(np.argmin(np.abs(traj["t"].to_numpy() - t)))
        tk = float(traj["t"].iloc[k])
        assert traj["omega"].iloc[k] == pytest.approx(ref(tk)[1], abs=5e-3), t
        assert traj["z_integral"].iloc[k] == pytest.approx(ref(tk)[2], abs=5e-4), t


def test_result_for_another_model_is_refused(workdir, identified):
    other = dict(identified, model="piezo_boucwen")
    path = _write(workdir / "other.json", other)
    p1 = idkit("simulate", "motor_lqr.toml", "--params", str(path), "--out", "sim_other", "--no-plots", cwd=workdir)
    p2 = idkit("certify", "motor_lqr.toml", "--params", str(path), "--out", "x.json", cwd=workdir)
    for p in (p1, p2):
        assert "idkit: loading user code from " in p.stderr  # the plant file is code: said each time it runs
        err = [ln for ln in p.stderr.strip().splitlines() if not ln.startswith("idkit: loading user code from ")]
        assert p.returncode == 2 and len(err) == 1, p.stderr
        assert "is for model 'piezo_boucwen', not 'dc_motor'" in err[0] and str(path) in err[0]
    assert not (workdir / "sim_other").exists() and not (workdir / "x.json").exists()


@pytest.mark.slow
def test_pipeline_with_a_plant_file(workdir):
    """``idkit run`` with ``[identify] model = "dc_motor.py"`` relative to the pipeline file."""
    shutil.copy(EXAMPLE / "pipeline_motor.toml", workdir / "pipeline_motor.toml")
    text = (workdir / "pipeline_motor.toml").read_text().replace("../../data/dc_motor_id.csv", "logs/run1.csv")
    (workdir / "pipeline_motor.toml").write_text(text)
    p = idkit("run", str(workdir / "pipeline_motor.toml"), "--out", str(workdir / "study"), cwd=ROOT.parent)
    assert p.returncode == 0, p.stdout + p.stderr
    cert = json.loads((workdir / "study" / "certificate.json").read_text())
    assert cert["verdict"] == "certified"
    true, _ = _truth()
    ident = json.loads((workdir / "study" / "identification.json").read_text())
    for n in ("K", "J", "b", "Tc"):
        lo, hi = ident["parameters"][n]["ci95"]
        assert lo <= true[n] <= hi


def test_scenario_file_with_its_own_conditions(workdir, identified):
    """examples/dc_motor/pi_scenario.py: a user's controller and its Routh-Hurwitz conditions, certified box."""
    shutil.copy(EXAMPLE / "pi_scenario.py", workdir / "pi_scenario.py")
    shutil.copy(EXAMPLE / "motor_pi_custom.toml", workdir / "motor_pi_custom.toml")
    p = idkit("certify", "motor_pi_custom.toml", "--out", "pi.cert.json", "--no-lmi", cwd=workdir)
    assert p.returncode == 0, p.stdout + p.stderr
    cert = json.loads((workdir / "pi.cert.json").read_text())
    assert cert["gain_set"]["verified"]
    (kp_lo, kp_hi), (ki_lo, ki_hi) = cert["gain_set"]["box"]["kp"], cert["gain_set"]["box"]["ki"]
    v = {k: e["value"] for k, e in identified["parameters"].items()}
    R, L, K, J, b = (v[k] for k in ("R", "L", "K", "J", "b"))  # b_e = b at 30 rad/s (sech^2(300) = 0)

    def hurwitz_margin(kp, ki):  # a2 a1 - a0 of the hand-derived characteristic polynomial
        return (R / L + b / J) * (R * b + K * (K + kp)) / (L * J) - K * ki / (L * J)

    # the binding corner is (kp_lo, ki_hi): inside the set, and the set ends just beyond it
    assert hurwitz_margin(kp_lo, ki_hi) > 0 and ki_lo > 0
    assert hurwitz_margin(kp_lo, ki_hi * 1.03) < 0 or hurwitz_margin(kp_lo * 0.9, ki_hi) < 0
    # every corner of the box, checked by eigenvalues of the closed-loop matrix assembled by hand
    for kp in (kp_lo, kp_hi):
        for ki in (ki_lo, ki_hi):
            A = np.array([[-R / L, -(K + kp) / L, 1 / L], [K / J, -b / J, 0.0], [0.0, -ki, 0.0]])
            assert np.all(np.linalg.eigvals(A).real < 0)
    p = idkit("simulate", "motor_pi_custom.toml", "--out", "sim_pi", "--no-plots", cwd=workdir)
    assert p.returncode == 0, p.stdout + p.stderr
    m = json.loads((workdir / "sim_pi" / "metrics.json").read_text())["runs"]["pi"]
    assert m["finite"] and m["tracking_max_after_transient"]["e"] < 0.2  # slower than the LQR (no derivative)
    import pandas as pd

    e = pd.read_csv(workdir / "sim_pi" / "trajectory.csv")["e"].to_numpy()  # the first run (pi)
    assert abs(e[-1]) < 5e-3  # the integral removes the steady-state error under Coulomb friction
