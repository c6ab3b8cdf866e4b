"""The generic scenario and ``--params`` against an external review (issue 10): refusals and honest claims.

Every case writes its own plant file, design and result into a temporary folder and runs the
CLI in-process.  References are independent of idkit's certifier: numpy eigenvalues of the
stored closed-loop matrix, a hand-derived PBH test, and hand-written result files.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from idkit.cli.main import main

PLANT = '''
import casadi as ca
from idkit import ModelBuilder


def build(growth: float = 0.0, extra: bool = False):
    b = ModelBuilder("pend")
    th = b.state("theta")
    w = b.state("omega")
    tau = b.input("tau")
    J = b.parameter("J", 0.05, lower=1e-3, upper=1.0)
    bv = b.parameter("bv", 0.02, lower=0.0, upper=0.5)
    mgl = b.parameter("mgl", 1.0, lower=0.1, upper=5.0)
    b.ode("theta", w)
    b.ode("omega", (tau - bv * w - mgl * ca.sin(th)) / J)
    if extra:  # a mode the input cannot reach: d' = growth * d
        d = b.state("d")
        b.ode("d", growth * d)
    b.output("angle", th)
    return b.build()
'''

LQR = '''
scenario = "generic"
[plant]
model = "plant.py"
{plant_extra}
[operating_point]
{op}
[controller]
kind = "lqr"
signal = "theta"
integral = true
q = {q}
r = [1.0]
[reference]
kind = "step"
amplitude = 0.1
time = 0.1
[simulation]
t_final = 0.3
dt = 1e-3
'''

PID = '''
scenario = "generic"
[plant]
model = "plant.py"
[operating_point]
states = {{ theta = {theta} }}
[controller]
kind = "pid"
kp = {kp}
ki = 1.0
kd = 0.2
tf = 0.01
signal = "theta"
[reference]
kind = "step"
amplitude = 0.1
time = 0.1
[simulation]
t_final = 0.3
dt = 1e-3
[certification]
corners = false
gain_box = false
'''


def _result(accepted: bool = True, model: str = "pend", drop: str = "") -> dict:
    vals = {"J": 0.06, "bv": 0.03, "mgl": 1.2}
    params = {n: {"value": v, "std": 0.01 * v, "ci95": [0.99 * v, 1.01 * v], "fixed": False}
              for n, v in vals.items() if n != drop}
    doc = {"model": model, "parameters": params,
           "solver": {"status": "converged" if accepted else "rejected", "success": accepted},
           "verdict": {"accepted": accepted,
                       "reasons": [] if accepted else ["lack of fit in angle of run.csv: residual RMS is 40 times "
                                                       "the noise level"]}}
    return doc


@pytest.fixture()
def rig(tmp_path):
    (tmp_path / "plant.py").write_text(PLANT)
    (tmp_path / "lqr.toml").write_text(LQR.format(plant_extra="", op="states = { theta = 0.3 }",
                                                  q="[10.0, 1.0, 100.0]"))
    (tmp_path / "good.json").write_text(json.dumps(_result(True)))
    (tmp_path / "bad.json").write_text(json.dumps(_result(False)))
    return tmp_path


def _run(capsys, *args: str) -> tuple[int, str, str]:
    rc = main(list(args))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


# -- 1: a result identify rejected is not used silently --------------------------------------------------------
def test_rejected_result_refused_by_certify_simulate_linearize(rig, capsys):
    d = str(rig)
    for args in (["certify", f"{d}/lqr.toml", "--params", f"{d}/bad.json", "--out", f"{d}/c.json"],
                 ["simulate", f"{d}/lqr.toml", "--params", f"{d}/bad.json", "--out", f"{d}/sim", "--no-plots",
                  "--no-compile", "--fixed-step"],
                 ["linearize", "--model", f"{d}/plant.py", "--params", f"{d}/bad.json", "--at", "theta=0"]):
        rc, out, err = _run(capsys, *args)
        assert rc == 2, (args[0], out, err)
        assert "bad.json" in err and "verdict.accepted = false" in err and "lack of fit" in err, err
        assert "--allow-rejected" in err
    assert not (rig / "c.json").exists() and not (rig / "sim").exists()
    # an accepted result goes through
    rc, out, err = _run(capsys, "certify", f"{d}/lqr.toml", "--params", f"{d}/good.json", "--out", f"{d}/c.json")
    assert rc == 0, err


def test_allow_rejected_is_recorded(rig, capsys):
    d = str(rig)
    rc, out, err = _run(capsys, "certify", f"{d}/lqr.toml", "--params", f"{d}/bad.json", "--allow-rejected",
                        "--out", f"{d}/c.json")
    assert rc in (0, 1), err
    assert "WARNING: --allow-rejected" in out
    cert = json.loads((rig / "c.json").read_text())
    assert cert["findings"][0].startswith("IDENTIFICATION REJECTED") and "lack of fit" in cert["findings"][0]
    assert "lack of fit" in cert["extra"]["identification_rejected"]
    # verify needs the same inputs (the flag is part of the embedded design)
    assert _run(capsys, "verify", f"{d}/c.json", "--design", f"{d}/lqr.toml", "--params", f"{d}/bad.json",
                "--allow-rejected")[0] == 0
    assert _run(capsys, "verify", f"{d}/c.json", "--design", f"{d}/lqr.toml", "--params", f"{d}/bad.json")[0] == 1
    rc, out, err = _run(capsys, "simulate", f"{d}/lqr.toml", "--params", f"{d}/bad.json", "--allow-rejected",
                        "--out", f"{d}/sim", "--no-plots", "--no-compile", "--fixed-step")
    assert rc in (0, 1), err
    assert "lack of fit" in json.loads((rig / "sim" / "metrics.json").read_text())["identification_rejected"]
    rc, out, err = _run(capsys, "linearize", "--model", f"{d}/plant.py", "--params", f"{d}/bad.json",
                        "--allow-rejected", "--at", "theta=0")
    assert rc == 0 and "lack of fit" in json.loads(out)["identification_rejected"]


def test_design_file_naming_a_rejected_result_is_refused(rig, capsys):
    d = str(rig)
    (rig / "own.toml").write_text((rig / "lqr.toml").read_text().replace('model = "plant.py"',
                                                                         'model = "plant.py"\nparams = "bad.json"'))
    rc, out, err = _run(capsys, "certify", f"{d}/own.toml", "--out", f"{d}/c.json")
    assert rc == 2 and "bad.json" in err and "verdict" in err


# -- 2: a result for another model, or lacking parameters -----------------------------------------------------
def test_predict_refuses_other_model_and_missing_parameters(rig, capsys):
    d = str(rig)
    (rig / "other.json").write_text(json.dumps(_result(True, model="heater")))
    (rig / "partial.json").write_text(json.dumps(_result(True, drop="bv")))
    rc, _, err = _run(capsys, "predict", "--model", f"{d}/plant.py", "--params", f"{d}/other.json",
                      "--data", f"{d}/none.csv", "--out", f"{d}/p.json")
    assert rc == 2 and "other.json" in err and "'heater', not 'pend'" in err
    rc, _, err = _run(capsys, "predict", "--model", f"{d}/plant.py", "--params", f"{d}/partial.json",
                      "--data", f"{d}/none.csv", "--out", f"{d}/p.json")
    assert rc == 2 and "partial.json" in err and "lacks parameter(s) bv" in err
    rc, _, err = _run(capsys, "certify", f"{d}/lqr.toml", "--params", f"{d}/partial.json", "--out", f"{d}/c.json")
    assert rc == 2 and "lacks parameter(s) bv" in err
    rc, _, err = _run(capsys, "predict", "--model", f"{d}/plant.py", "--params", f"{d}/good.json",
                      "--data", f"{d}/none.csv", "--out", f"{d}/p.csv")
    assert rc == 2 and ".json" in err


# -- 3: the local-stability claim only when the loop is Hurwitz ----------------------------------------------
@pytest.mark.parametrize("kp", [5.0, 0.2])
def test_stability_claim_follows_the_hurwitz_proof(tmp_path, capsys, kp):
    (tmp_path / "plant.py").write_text(PLANT)
    # inverted (theta = pi): kp = 0.2 < mgl cannot hold it up, kp = 5 can
    (tmp_path / "pid.toml").write_text(PID.format(theta=np.pi, kp=kp))
    rc, out, err = _run(capsys, "certify", str(tmp_path / "pid.toml"), "--out", str(tmp_path / "c.json"))
    cert = json.loads((tmp_path / "c.json").read_text())
    stable = bool(np.max(np.linalg.eigvals(np.array(cert["extra"]["A_cl"])).real) < 0)  # numpy reference
    assert stable == (kp == 5.0)
    claim = [f for f in cert["findings"] if "Lyapunov's indirect method" in f]
    if stable:
        assert rc == 0 and cert["verdict"] == "certified" and claim and "follows" in claim[0]
    else:
        assert rc == 1 and cert["verdict"] != "certified" and not claim
        assert any("NOT Hurwitz" in f for f in cert["findings"])


def test_exact_hurwitz_against_numpy_eigenvalues():
    from idkit.scenarios.generic import exact_hurwitz

    rng = np.random.default_rng(3)
    decided = 0
    for _ in range(60):
        n = int(rng.integers(1, 6))
        A = rng.normal(size=(n, n)) - rng.uniform(0, 1.5) * np.eye(n)
        re = np.max(np.linalg.eigvals(A).real)
        if abs(re) < 1e-6:
            continue
        assert exact_hurwitz(A) is bool(re < 0)
        decided += 1
    assert decided > 50
    assert exact_hurwitz(np.diag([-1.0, 0.0])) is False  # on the axis: not Hurwitz
    assert exact_hurwitz(np.zeros((9, 9))) is None        # too large to decide here


# -- 6: stabilisability before the LQR design ----------------------------------------------------------------
def test_uncontrollable_unstable_mode_is_refuted(tmp_path, capsys):
    (tmp_path / "plant.py").write_text(PLANT)
    for growth, name in ((0.5, "unstab.toml"), (-0.5, "stab.toml")):
        (tmp_path / name).write_text(LQR.format(plant_extra=f"options = {{ extra = true, growth = {growth} }}",
                                                op="states = { theta = 0.3 }", q="[10.0, 1.0, 1.0, 100.0]"))
    rc, out, err = _run(capsys, "certify", str(tmp_path / "unstab.toml"), "--out", str(tmp_path / "c.json"))
    assert rc == 1, err
    assert "unstab.toml" in err and "(A, B) is not stabilisable: mode at s = 0.5 is uncontrollable" in err
    assert "Riccati" not in err
    # the same mode decaying: stabilisable, the LQR design is built and certified
    rc, out, err = _run(capsys, "certify", str(tmp_path / "stab.toml"), "--out", str(tmp_path / "c.json"))
    assert rc == 0, err


def test_pbh_numerical_flag_without_exact_proof_is_bad_input():
    from idkit.errors import DesignError, SolverError
    from idkit.scenarios.generic import _check_stabilisable

    # hand-derived: an oscillator x1' = x2, x2' = -x1 (poles +-j) not reached by u; complex mode -> numerical only
    A = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    B = np.array([[0.0], [0.0], [1.0]])
    with pytest.raises(DesignError, match="not stabilisable: mode at s = 0[+-]1j"):
        _check_stabilisable(A, B, "d.toml")
    with pytest.raises(SolverError, match="mode at s = 2 is uncontrollable.*exact"):
        _check_stabilisable(np.diag([2.0, -1.0]), np.array([[0.0], [1.0]]), "d.toml")
    _check_stabilisable(np.diag([2.0, -1.0]), np.array([[1.0], [0.0]]), "d.toml")  # the unstable mode is reached


# -- 9: no equilibrium at the operating point ----------------------------------------------------------------
def test_no_equilibrium_names_the_design_and_operating_point(rig, capsys):
    # tau = 5 > mgl = 1 cannot be balanced by gravity at any angle: no equilibrium
    (rig / "noeq.toml").write_text(LQR.format(plant_extra="", op="inputs = { tau = 5.0 }", q="[10.0, 1.0, 100.0]"))
    rc, out, err = _run(capsys, "certify", str(rig / "noeq.toml"), "--out", str(rig / "c.json"))
    assert rc == 2 and "noeq.toml" in err and "key 'operating_point'" in err and "no operating point" in err


# -- 4: verify a user-plant certificate: --design, and --params when it embeds identified ranges -------------
def test_verify_needs_params_when_the_certificate_embeds_them(rig, capsys):
    import idkit

    d = str(rig)
    assert _run(capsys, "certify", f"{d}/lqr.toml", "--params", f"{d}/good.json", "--out", f"{d}/c.json")[0] == 0
    rc, _, err = _run(capsys, "verify", f"{d}/c.json")
    assert rc == 2 and "--design" in err
    rc, _, err = _run(capsys, "verify", f"{d}/c.json", "--design", f"{d}/lqr.toml")
    assert rc == 2 and "--params" in err
    assert _run(capsys, "verify", f"{d}/c.json", "--design", f"{d}/lqr.toml", "--params", f"{d}/good.json")[0] == 0
    assert idkit.verify(f"{d}/c.json", design=f"{d}/lqr.toml", params=f"{d}/good.json") == []


# -- 5: load_result with a model name or plant file ----------------------------------------------------------
def test_load_result_takes_a_plant_path(rig):
    import idkit
    from idkit.errors import DataError

    rep = idkit.load_result(rig / "good.json", str(rig / "plant.py"))
    assert rep.values == {"J": 0.06, "bv": 0.03, "mgl": 1.2} and rep.rejection is None
    assert "lack of fit" in idkit.load_result(rig / "bad.json").rejection
    with pytest.raises(TypeError, match="model must be an idkit Model"):
        idkit.load_result(rig / "good.json", 3)
    with pytest.raises(DataError, match="is for model 'pend', not 'dc_motor'"):
        idkit.load_result(rig / "good.json", str(Path(__file__).resolve().parents[1] / "examples" / "dc_motor"
                                                 / "dc_motor.py"))


# -- 7, 11: user-file mistakes ---------------------------------------------------------------------------------
def test_sys_exit_in_a_plant_file_is_an_error_not_success(tmp_path, capsys):
    (tmp_path / "exits.py").write_text(PLANT.replace('    b.ode("theta", w)', '    import sys; sys.exit(0)\n'
                                                                                '    b.ode("theta", w)'))
    (tmp_path / "exits_top.py").write_text("import sys\nsys.exit(3)\n")
    rc, out, err = _run(capsys, "describe", str(tmp_path / "exits.py"))
    assert rc == 2 and "exits.py:" in err and "build() raised SystemExit" in err
    rc, out, err = _run(capsys, "describe", str(tmp_path / "exits_top.py"))
    assert rc == 2 and "exits_top.py:2" in err and "SystemExit" in err
    # Ctrl-C inside build is not swallowed: the dispatcher reports an interrupt (130)
    (tmp_path / "ctrlc.py").write_text("def build():\n    raise KeyboardInterrupt\n")
    rc, out, err = _run(capsys, "describe", str(tmp_path / "ctrlc.py"))
    assert rc == 130 and "interrupted" in err


def test_directory_and_half_bounds_are_named(tmp_path, capsys):
    (tmp_path / "dirplant.py").mkdir()
    rc, _, err = _run(capsys, "describe", str(tmp_path / "dirplant.py"))
    assert rc == 2 and "is a directory" in err
    (tmp_path / "half.py").write_text(PLANT.replace('b.parameter("bv", 0.02, lower=0.0, upper=0.5)',
                                                    'b.parameter("bv", 0.02, lower=0.0)'))
    rc, _, err = _run(capsys, "describe", str(tmp_path / "half.py"))
    line = 1 + PLANT.split('b.parameter("bv"')[0].count("\n")
    assert rc == 2 and f"half.py:{line}:" in err and "'bv' has no upper bound" in err


# -- 10: a staircase input reconstructed as foh: the rejection says try --hold zoh ----------------------------
FIRST_ORDER = '''
from idkit import ModelBuilder


def build():
    b = ModelBuilder("lag")
    x = b.state("x")
    u = b.input("u")
    a = b.parameter("a", 3.0, lower=0.1, upper=50.0)
    k = b.parameter("k", 2.0, lower=0.1, upper=50.0)
    b.ode("x", -a * x + k * u)
    b.output("y", x)
    return b.build()
'''


def test_staircase_rejection_suggests_zoh(tmp_path, capsys):
    from idkit.cli.identify import looks_piecewise_constant

    # exact discretisation of x' = -a x + k u under a zero-order hold (independent of idkit's integrator)
    a, k, dt = 5.0, 2.0, 0.05
    rng = np.random.default_rng(0)
    u = np.repeat(rng.choice([-1.0, 1.0], size=40), 5)
    x = np.zeros(u.size)
    for i in range(u.size - 1):
        x[i + 1] = np.exp(-a * dt) * x[i] + k / a * (1 - np.exp(-a * dt)) * u[i]
    y = x + 1e-4 * rng.standard_normal(u.size)
    t = dt * np.arange(u.size)
    (tmp_path / "lag.py").write_text(FIRST_ORDER)
    (tmp_path / "log.csv").write_text("t,u,y\n" + "".join(f"{a_:.10g},{b_:.10g},{c_:.10g}\n"
                                                         for a_, b_, c_ in zip(t, u, y)))
    assert looks_piecewise_constant(u) and not looks_piecewise_constant(np.sin(t))
    base = ["identify", "--model", str(tmp_path / "lag.py"), "--data", str(tmp_path / "log.csv"), "--no-fit-x0",
            "--x0", "x=0"]
    rc, out, err = _run(capsys, *base, "--out", str(tmp_path / "r_auto.json"))
    assert rc == 5 and "looks piecewise constant" in err and "--hold zoh" in err, err
    rc, out, err = _run(capsys, *base, "--hold", "zoh", "--out", str(tmp_path / "r_zoh.json"))
    assert rc == 0, err
    vals = {n: e["value"] for n, e in json.loads((tmp_path / "r_zoh.json").read_text())["parameters"].items()}
    assert abs(vals["a"] - a) < 0.05 * a and abs(vals["k"] - k) < 0.05 * k
    rc, out, err = _run(capsys, "predict", "--model", str(tmp_path / "lag.py"), "--params", str(tmp_path / "r_zoh.json"),
                        "--data", str(tmp_path / "log.csv"), "--out", str(tmp_path / "pred.json"))
    assert rc == 0 and "predict: input hold foh" in out, err  # says which hold it used (chosen from the data)


# -- 11: linearize --trim with consistent extra values; describe exit code ----------------------------------
def test_linearize_trim_accepts_consistent_extra_values(rig, capsys):
    plant = str(rig / "plant.py")
    rc, out, err = _run(capsys, "linearize", "--model", plant, "--at", "theta=0.3", "--at", "omega=0", "--trim")
    assert rc == 0, err
    doc = json.loads(out)
    # analytic equilibrium of J w' = tau - bv w - mgl sin(theta) at rest: tau = mgl sin(theta), nominal mgl = 1
    assert doc["u_op"][0] == pytest.approx(np.sin(0.3), abs=1e-10)
    # and the Jacobian: d(omega')/d(theta) = -mgl cos(theta) / J
    assert doc["A"][1][0] == pytest.approx(-np.cos(0.3) / 0.05, rel=1e-9)
    rc, out, err = _run(capsys, "linearize", "--model", plant, "--at", "theta=0.3", "--at", "omega=1", "--trim")
    assert rc == 2 and "key '--at'" in err and "not consistent" in err
    rc, out, err = _run(capsys, "linearize", "--model", plant, "--at", "tau=0", "--trim")  # one given: theta, omega free
    assert rc == 0 and json.loads(out)["xdot_op"] == pytest.approx([0.0, 0.0], abs=1e-9)


def test_describe_exits_1_on_an_error_finding(tmp_path, capsys):
    (tmp_path / "nom.py").write_text(PLANT.replace('b.parameter("bv", 0.02, lower=0.0, upper=0.5)',
                                                   'b.parameter("bv", 0.9, lower=0.0, upper=0.5)'))
    rc, out, err = _run(capsys, "describe", str(tmp_path / "nom.py"))
    # a nominal outside its own bounds is refused where it is declared, by every command (issue 21)
    assert rc == 2 and "nom.py:" in err and "parameter bv: nominal value 0.9 lies outside its own bounds" in err
    (tmp_path / "ok.py").write_text(PLANT)
    assert _run(capsys, "describe", str(tmp_path / "ok.py"))[0] == 0
