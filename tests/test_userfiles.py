"""Plant files, scenario files, entry points, the generic scenario's pieces, linearize, results, the public API."""
from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import solve_continuous_are

from idkit.cli.main import main
from idkit.errors import DataError, DesignError
from idkit.models import get_model

ROOT = Path(__file__).resolve().parents[1]
MOTOR = ROOT / "examples" / "dc_motor" / "dc_motor.py"


_NOTE = "idkit: loading user code from "


def _error_lines(err: str) -> list[str]:
    """stderr without the note printed each time a plant or scenario file runs (issue 12)."""
    return [ln for ln in err.strip().splitlines() if not ln.startswith(_NOTE)]

FIRST_ORDER = '''
from idkit import ModelBuilder


def build(gain: float = 2.0):
    b = ModelBuilder("first_order")
    x = b.state("x", unit="m")
    u = b.input("u", unit="V")
    a = b.parameter("a", 1.0, lower=0.01, upper=100.0, unit="1/s")
    k = b.parameter("k", gain, lower=0.01, upper=100.0, unit="m/(V s)")
    b.ode("x", -a * x + k * u)
    b.output("y", x)
    return b.build()


def other():
    return build(gain=5.0)
'''


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text).lstrip())
    return path


# -------------------------------------------------------------------------------------------- plant files
def test_plant_file_and_factory(tmp_path):
    f = _write(tmp_path / "plant.py", FIRST_ORDER)
    m = get_model(str(f))
    assert m.name == "first_order" and m.parameters["k"].nominal == 2.0
    assert get_model(str(f), gain=3.0).parameters["k"].nominal == 3.0
    assert get_model(f"{f}:other").parameters["k"].nominal == 5.0
    from idkit import ModelBuilder
    from idkit.model import ModelBuilder as MB

    assert ModelBuilder is MB


BAD_FILES = {
    "syntax.py": ("x = 1\ndef build(:\n    pass\n", 2, "syntax error"),
    "nobuild.py": ("x = 1\n", 1, "no function 'build'"),
    "notmodel.py": ("\n\ndef build():\n    return 3\n", 3, "returned int, not an idkit Model"),
    "nobounds.py": ("from idkit import ModelBuilder\n\ndef build():\n    b = ModelBuilder('nb')\n    x = b.state('x')\n"
                    "    a = b.parameter('a', 1.0, lower=0.0)\n    b.ode('x', -a * x)\n    return b.build()\n", 6,
                    "parameter 'a' has no upper bound"),
    "raises.py": ("def build():\n    y = 2\n    return y / 0\n", 3, "build() raised ZeroDivisionError"),
    "import_error.py": ("import numpy\nimport not_a_module_anywhere\n", 2, "ModuleNotFoundError"),
    "builder_error.py": ("from idkit import ModelBuilder\n\ndef build():\n    b = ModelBuilder('e')\n    b.state('x')\n"
                         "    return b.build()\n", 6, "no ode for states"),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_mistakes_in_a_plant_file_are_one_line_with_file_and_line(tmp_path, capsys, name):
    text, line, msg = BAD_FILES[name]
    f = tmp_path / name
    f.write_text(text)
    assert main(["describe", str(f)]) == 2
    err = _error_lines(capsys.readouterr().err)
    assert len(err) == 1, err
    assert f"{f.resolve()}:{line}:" in err[0] and msg in err[0], err[0]


def test_unknown_option_and_missing_file(tmp_path, capsys):
    f = _write(tmp_path / "plant.py", FIRST_ORDER)
    assert main(["describe", str(f), "--option", "bogus=1"]) == 2
    assert main(["describe", str(tmp_path / "nope.py")]) == 2
    assert main(["describe", "no_such_model"]) == 2
    err = _error_lines(capsys.readouterr().err)
    assert len(err) == 3
    assert f"{f.resolve()}:4:" in err[0] and "takes no option 'bogus'" in err[0] and "gain" in err[0]
    assert "plant file not found" in err[1]
    assert "unknown model 'no_such_model'" in err[2] and "path/to/plant.py" in err[2]


@pytest.mark.slow  # tests/test_user_plant.py identifies through a plant file in the default run
def test_identify_takes_a_plant_file(tmp_path):
    f = _write(tmp_path / "plant.py", FIRST_ORDER)
    # a log made here in plain numpy: exact solution of x' = -a x + k u for a zero-order-held u
    rng = np.random.default_rng(3)
    dt, n, a, k = 0.01, 600, 1.7, 2.6
    u = np.repeat(rng.uniform(-1, 1, n // 50), 50)
    x = np.zeros(n)
    for i in range(n - 1):
        x[i + 1] = math.exp(-a * dt) * x[i] + k / a * (1 - math.exp(-a * dt)) * u[i]
    y = x + rng.normal(0, 1e-3, n)
    lines = ["t,u,y"] + [f"{i * dt:.4f},{u[i]:.8f},{y[i]:.8f}" for i in range(n)]
    (tmp_path / "log.csv").write_text("\n".join(lines) + "\n")
    out = tmp_path / "r.json"
    p = subprocess.run([sys.executable, "-m", "idkit", "identify", "--model", "plant.py", "--data", "log.csv", "--hold",
                        "zoh", "--no-fit-x0", "--out", str(out)], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    doc = json.loads(out.read_text())
    for n_, true in (("a", a), ("k", k)):
        lo, hi = doc["parameters"][n_]["ci95"]
        assert lo <= true <= hi


# -------------------------------------------------------------------------------------------- entry points
def test_entry_point_plugins(tmp_path, monkeypatch, capsys):
    pkg = tmp_path / "site" / "myplants"
    _write(pkg / "__init__.py", "")
    _write(pkg / "pend.py", FIRST_ORDER)
    dist = tmp_path / "site" / "myplants-0.1.dist-info"
    _write(dist / "METADATA", "Metadata-Version: 2.1\nName: myplants\nVersion: 0.1\n")
    _write(dist / "entry_points.txt", "[idkit.models]\nmy_first_order = myplants.pend\nmy_other = myplants.pend:other\n"
                                      "[idkit.scenarios]\nmy_broken = myplants.nothing_here\nmy_loop = myplants.loop\n")
    _write(pkg / "loop.py", SCENARIO)
    _write(tmp_path / "rig" / "plant.py", FIRST_ORDER)
    design = _write(tmp_path / "rig" / "loop.toml", 'scenario = "my_loop"\nplant = "plant.py"\n[gains]\nkp = 3.0\n')
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    assert get_model("my_first_order").parameters["k"].nominal == 2.0
    assert get_model("my_other").parameters["k"].nominal == 5.0
    from idkit.models import available_models
    from idkit.scenario import load_scenario

    assert "my_first_order" in available_models()
    assert main(["models"]) == 0 and "my_first_order" in capsys.readouterr().out
    with pytest.raises(DesignError, match="entry point 'my_broken'.*does not load"):
        load_scenario("my_broken")
    from idkit.scenario import load_design

    mod, d = load_design(str(design))  # an installed scenario; its plant file relative to the design file
    assert mod.NAME == "my_p_loop" and d.plant == str((tmp_path / "rig" / "plant.py").resolve())
    assert main(["certify", str(design), "--out", str(tmp_path / "c.json"), "--no-lmi", "--no-box"]) == 0


# -------------------------------------------------------------------------------------------- scenario files
SCENARIO = '''
"""A user's scenario: a P controller on the first-order plant, with its gain condition."""
from dataclasses import dataclass, field

from idkit.certification.conditions import Condition
from idkit.certification.problem import CertificationProblem
from idkit.controller import ControllerBuilder
from idkit.models import get_model
from idkit.references import ReferenceSpec
from idkit.scenario import Run

NAME = "my_p_loop"


@dataclass(frozen=True)
class Gains:
    kp: float = 1.0


@dataclass(frozen=True)
class Design:
    scenario: str
    plant: str = "plant.py"
    gains: Gains = field(default_factory=Gains)


def resolve_paths(data, base):
    if "plant" in data:
        data["plant"] = str((base / data["plant"]).resolve())
    return data


def _controller(plant):
    cb = ControllerBuilder("p", plant)
    kp = cb.gain("kp", 1.0, lower=0.0, upper=100.0)
    r = cb.reference("r", derivatives=0)[0]
    cb.law("u", kp * (r - plant.state("x")))
    return cb.build()


def runs(design):
    plant = get_model(design.plant)
    return [Run("p", plant, _controller(plant), {"r": ReferenceSpec(kind="constant", offset=1.0)}, 1.0, 1e-3,
                gains={"kp": design.gains.kp})]


def certification(design, identified=None):
    # closed loop x' = -(a + k kp) x + ...: stable iff a + k kp > 0 (a = 1, k = 2)
    cond = Condition("pole", "a + k kp > 0", lambda v, o: 1.0 + 2.0 * v["kp"], True, "user")
    return CertificationProblem(design=NAME, point={"kp": design.gains.kp}, conditions=[cond])
'''


def test_scenario_file_relative_to_the_design(tmp_path, monkeypatch):
    _write(tmp_path / "plants" / "plant.py", FIRST_ORDER)
    _write(tmp_path / "scen" / "my_scenario.py", SCENARIO)
    d = _write(tmp_path / "designs" / "loop.toml",
               'scenario = "../scen/my_scenario.py"\nplant = "../plants/plant.py"\n[gains]\nkp = 3.0\n')
    monkeypatch.chdir(ROOT)  # paths are taken against the design file, not the cwd
    from idkit.scenario import load_design
    from idkit.simulation.runner import simulate_run

    mod, design = load_design(str(d))
    assert mod.NAME == "my_p_loop" and design.gains.kp == 3.0
    res = simulate_run(mod.runs(design)[0])
    # x' = -x + 2 * 3 (1 - x) from x = 0: x(t) = 6/7 (1 - exp(-7 t))
    t, x = res.time, res.states[:, 0]
    assert np.allclose(x, 6 / 7 * (1 - np.exp(-7 * t)), atol=1e-8)
    assert main(["certify", str(d), "--out", str(tmp_path / "c.json"), "--no-lmi"]) == 0
    assert main(["certify", str(d), "--set", "gains.kp=-1.0", "--out", str(tmp_path / "c2.json"), "--no-box"]) == 1


def test_scenario_file_without_the_contract(tmp_path, capsys):
    _write(tmp_path / "s.py", "NAME = 'x'\n")
    d = _write(tmp_path / "d.toml", 'scenario = "s.py"\n')
    assert main(["simulate", str(d), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert f"{(tmp_path / 's.py').resolve()}:1:" in err and "Design, runs missing" in err


# -------------------------------------------------------------------------------------------- library
def test_lqr_against_scipy():
    from idkit.controllers.library import lqr

    rng = np.random.default_rng(7)
    for n, m in ((2, 1), (4, 2), (5, 1)):
        A = rng.normal(size=(n, n))
        B = rng.normal(size=(n, m))
        Q = np.diag(rng.uniform(0.5, 2.0, n))
        R = np.diag(rng.uniform(0.5, 2.0, m))
        K, P = lqr(A, B, Q, R)
        P_ref = solve_continuous_are(A, B, Q, R)
        assert np.allclose(P, P_ref, rtol=1e-8, atol=1e-10)
        assert np.all(np.linalg.eigvals(A - B @ K).real < 0)
    with pytest.raises(DesignError, match="no stabilising solution"):
        lqr(np.array([[1.0, 0], [0, 2.0]]), np.array([[1.0], [0.0]]), np.eye(2), np.eye(1))  # not stabilisable


def test_trim_of_the_motor_matches_the_hand_solution():
    from idkit.controllers.library import trim

    m = get_model(str(MOTOR))
    v = m.parameters.as_dict()
    x, u, res = trim(m, m.parameters.nominal, {"omega": 12.0}, {})
    i = (v["b"] * 12.0 + v["Tc"] * math.tanh(12.0 / 0.1)) / v["K"]
    assert x == pytest.approx([i, 12.0], rel=1e-10) and u == pytest.approx([v["R"] * i + v["K"] * 12.0], rel=1e-10)
    with pytest.raises(DesignError, match="give 1 of the states and inputs"):
        trim(m, m.parameters.nominal, {}, {})


def test_pid_closed_loop_poles_first_order(tmp_path):
    """PI + filtered D on x' = -a x + k u: the characteristic polynomial derived by hand."""
    from idkit.controllers.library import closed_loop_jacobian, pid

    m = get_model(str(_write(tmp_path / "plant.py", FIRST_ORDER)))
    kp, ki, kd, tf, a, k = 0.8, 3.0, 0.05, 0.02, 1.0, 2.0
    c = pid(m, signal=m.state("x"), input="u", kp=kp, ki=ki, kd=kd, tf=tf, tt=0.1, u_min=-5, u_max=5)
    J, F = closed_loop_jacobian(c, m.parameters.nominal, c.gains.nominal, [0.5], [0.25, 0.5], 0.5)
    assert np.max(np.abs(F)) < 1e-14  # an equilibrium: u = I = a x / k = 0.25
    # states (x, I, y_f): x' = -a x + k (kp (r - x) + I - kd (x - y_f)/tf), I' = ki (r - x), y_f' = (x - y_f)/tf
    A = np.array([[-a - k * kp - k * kd / tf, k, k * kd / tf], [-ki, 0, 0], [1 / tf, 0, -1 / tf]])
    assert np.allclose(J, A, rtol=1e-12, atol=1e-12)


# -------------------------------------------------------------------------------------------- references
def test_new_references_against_closed_forms(tmp_path):
    from idkit.references import ReferenceSpec, csv_reference, reference_expression, schroeder_phases

    t = ca.SX.sym("t")

    def ev(spec, ts):
        f = ca.Function("r", [t], [reference_expression(spec, t)])
        return np.array([float(f(x)) for x in ts])

    ts = np.linspace(0, 3, 31)
    assert np.array_equal(ev(ReferenceSpec(kind="step", offset=1.0, amplitude=2.0, step_time=1.0), ts),
                          np.where(ts >= 1.0, 3.0, 1.0))
    amps, freqs = (1.0, 0.5, 0.25), (0.5, 1.0, 2.0)
    ph = schroeder_phases(3)
    want = 0.2 + sum(a * np.sin(2 * np.pi * f * ts + p) for a, f, p in zip(amps, freqs, ph))
    assert np.allclose(ev(ReferenceSpec(kind="multisine", offset=0.2, amplitudes=amps, frequencies=freqs), ts), want,
                       atol=1e-14)
    (tmp_path / "ref.csv").write_text("t,speed\n0,0\n1,10\n2,10\n3,4\n")
    spec = csv_reference(str(tmp_path / "ref.csv"), "speed")
    assert np.allclose(ev(spec, [-1, 0.5, 1.5, 2.5, 5.0]), [0, 5, 10, 7, 4])
    with pytest.raises(DataError, match="nope"):
        csv_reference(str(tmp_path / "ref.csv"), "nope")
    with pytest.raises(ValueError):
        ReferenceSpec(kind="multisine", amplitudes=(1.0,), frequencies=())


# -------------------------------------------------------------------------------------------- linearize
def test_linearize_cli_against_hand_jacobians(tmp_path):
    out = tmp_path / "lin.json"
    assert main(["linearize", "--model", str(MOTOR), "--at", "omega=0.05", "--at", "i=0.3", "--at", "V=1.0",
                 "--set", "Tc=0.04", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    m = get_model(str(MOTOR))
    v = dict(m.parameters.as_dict(), Tc=0.04)
    R, L, K, J, b, Tc = (v[k] for k in ("R", "L", "K", "J", "b", "Tc"))
    beff = b + Tc / 0.1 / math.cosh(0.05 / 0.1) ** 2
    assert np.allclose(doc["A"], [[-R / L, -K / L], [K / J, -beff / J]], rtol=1e-12)
    assert np.allclose(doc["B"], [[1 / L], [0.0]]) and np.allclose(doc["C"], np.eye(2)) and np.allclose(doc["D"], 0)
    assert doc["x_op"] == [0.3, 0.05] and doc["u_op"] == [1.0] and doc["parameters"]["Tc"] == 0.04
    xdot = [(1.0 - R * 0.3 - K * 0.05) / L, (K * 0.3 - b * 0.05 - Tc * math.tanh(0.5)) / J]
    assert np.allclose(doc["xdot_op"], xdot, rtol=1e-12)
    assert main(["linearize", "--model", str(MOTOR), "--at", "omega=20", "--trim", "--out", str(out)]) == 0
    assert np.max(np.abs(json.loads(out.read_text())["xdot_op"])) < 1e-9
    assert main(["linearize", "--model", str(MOTOR), "--at", "speed=1"]) == 2


def test_to_statespace_needs_control_or_matches():
    m = get_model(str(MOTOR))
    try:
        import control  # noqa: F401
    except ImportError:
        from idkit.errors import ModelError

        with pytest.raises(ModelError, match=r"pip install 'idkit\[control\]'"):
            m.to_statespace(x0=[0.0, 1.0], u0=[0.0])
        return
    ss = m.to_statespace(x0=[0.0, 1.0], u0=[0.0])
    from idkit.model import linearize

    A, B, C, D = linearize(m, [0.0, 1.0], [0.0])
    assert np.allclose(ss.A, A) and np.allclose(ss.B, B) and np.allclose(ss.C, C) and np.allclose(ss.D, D)


# -------------------------------------------------------------------------------------------- results, API
def _result(tmp_path: Path) -> Path:
    doc = {"model": "dc_motor", "parameters": {
        "R": {"value": 2.0, "std": None, "ci95": None, "fixed": True},
        "K": {"value": 0.12, "std": 0.001, "ci95": [0.118, 0.122], "fixed": False},
        "J": {"value": 0.002, "std": 1e-5, "ci95": [0.00198, 0.00202], "fixed": False},
        # a real result lists every parameter of the model (the fixed ones with "fixed": true)
        **{n: {"value": v, "std": None, "ci95": None, "fixed": True} for n, v in
           (("L", 0.01), ("b", 1e-4), ("Tc", 0.01))}},
        "fit": {"rmse": {"speed": 0.05}, "nrmse_percent": {"speed": 0.1}},
        "solver": {"status": "converged", "success": True, "iterations": 7}}
    p = tmp_path / "result.json"
    p.write_text(json.dumps(doc))
    return p


def test_load_result_summary_pandas_corners(tmp_path):
    import idkit

    m = get_model(str(MOTOR))
    rep = idkit.load_result(_result(tmp_path), m)
    text = rep.summary()
    assert "N m/A" in text and "[0.118, 0.122]" in text and "fixed" in text and "RMSE 0.05" in text
    df = rep.to_pandas()
    assert list(df.index)[:3] == ["R", "K", "J"] and df.loc["K", "ci95_high"] == 0.122 and df.loc["J", "unit"] == "kg m^2"
    corners = rep.corners()
    assert len(corners) == 4 and {(c["K"], c["J"]) for c in corners} == {(0.118, 0.00198), (0.118, 0.00202),
                                                                        (0.122, 0.00198), (0.122, 0.00202)}
    assert all(c["R"] == 2.0 for c in corners)
    assert rep.plot() is not None
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"model": "dc_motor", "parameters": {"K": {"value": 0.1, "ci95": [0.2, 0.3]}}}))
    with pytest.raises(DataError, match="bad 95 % interval"):
        idkit.load_result(bad)
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"model": "ehs_pump", "parameters": {"K": {"value": 0.1}}}))
    with pytest.raises(DataError, match="is for model 'ehs_pump', not 'dc_motor'"):
        idkit.load_result(other, m)


def test_import_idkit_is_lazy_and_exposes_the_api():
    code = ("import sys, idkit; assert 'casadi' not in sys.modules, 'casadi imported eagerly'; "
            "names = ['ModelBuilder', 'identify', 'predict', 'certify', 'verify', 'simulate', 'load_design', "
            "'load_result']; assert all(callable(getattr(idkit, n)) for n in names); "
            "assert set(names) <= set(dir(idkit)); print('ok')")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout.strip() == "ok", p.stderr


def test_api_certify_and_simulate_generic(tmp_path):
    import idkit

    _write(tmp_path / "plant.py", FIRST_ORDER)
    d = _write(tmp_path / "d.toml", '''
        scenario = "generic"
        [plant]
        model = "plant.py"
        [operating_point]
        states = { x = 1.0 }
        [controller]
        kind = "state_feedback"
        signal = "x"
        integral = false
        gain = [1.5]
        [reference]
        kind = "step"
        amplitude = 0.5
        time = 0.1
        [simulation]
        t_final = 2.0
        dt = 1e-3
        ''')
    cert = idkit.certify(d, box=False, lmi=False)
    assert cert.verdict == "certified" and cert.verify(design=d) == []
    # x' = -x + 2 u, u = 0.5 - 1.5 (x - 1) + N (r - 1), N = (a + k K) / k = 2: closed-loop pole -4
    assert np.allclose(cert.data["extra"]["A_cl"], [[-4.0]])
    [(run, res)] = idkit.simulate(d)
    t, x = res.time, res.states[:, 0]
    want = np.where(t < 0.1, 1.0, 1.5 - 0.5 * np.exp(-4 * (t - 0.1)))
    # the hard step lands inside one RK4 step (its last stage already sees the new value): an O(dt) error at
    # the jump, about dt * |x'| / 6 = 3.3e-4 here, which the loop then forgets like exp(-4 t)
    assert np.max(np.abs(x - want)[t > 0.11]) < 5e-4
    assert np.max(np.abs(x - want)[t > 1.5]) < 5e-4 * math.exp(-4 * 1.3)  # the reference gain N puts y at r
    assert np.max(np.abs(x - want)[t < 0.1]) < 1e-12


GENERIC = '''
scenario = "generic"
[plant]
model = "plant.py"
[operating_point]
states = { x = 1.0 }
[controller]
kind = "lqr"
signal = "x"
q = [1.0, 10.0]
r = [0.1]
[simulation]
t_final = 0.5
'''


@pytest.mark.parametrize("edit, key, msg", [
    (("q = [1.0, 10.0]", "q = [1.0]"), "controller.q", "needs 2 diagonal entries"),
    (('signal = "x"', 'signal = "nope"'), "controller.signal", "neither a state nor an output"),
    (("states = { x = 1.0 }", "states = { }"), "operating_point", "give 1 of the states and inputs"),
    (('kind = "lqr"', 'kind = "fuzzy"'), "controller.kind", "must be one of"),
    (('model = "plant.py"', 'model = "plant.py"\nvalues = { zz = 1.0 }'), "plant.values.zz", "not a parameter"),
    (("r = [0.1]", "r = [0.1]\nlimits = { u = [1.0, -1.0] }"), "controller.limits.u", "lower < upper"),
    (("r = [0.1]", "r = [0.1]\nlimits = { u = [-0.4, 0.4] }"), "controller.limits.u", "u = 0.5, not strictly inside"),
])
def test_generic_design_mistakes_name_file_and_key(tmp_path, capsys, edit, key, msg):
    _write(tmp_path / "plant.py", FIRST_ORDER)
    d = _write(tmp_path / "d.toml", GENERIC.replace(*edit))
    assert main(["certify", str(d), "--out", str(tmp_path / "c.json")]) == 2
    err = _error_lines(capsys.readouterr().err)
    assert len(err) == 1 and str(d) in err[0] and f"key '{key}'" in err[0] and msg in err[0], err
    assert not (tmp_path / "c.json").exists()


def test_unstable_closed_loop_is_refuted(tmp_path, capsys):
    """Positive feedback (kp = -2 on x' = -x + 2 u: pole +3 with the integral): refuted, and the refutation verifies."""
    _write(tmp_path / "plant.py", FIRST_ORDER)
    text = GENERIC.replace('kind = "lqr"', 'kind = "pid"\nkp = -2.0\nki = 0.5').replace("q = [1.0, 10.0]\n", "")
    d = _write(tmp_path / "d.toml", text.replace("r = [0.1]\n", ""))
    out = tmp_path / "c.json"
    assert main(["certify", str(d), "--out", str(out), "--no-lmi"]) == 1
    cert = json.loads(out.read_text())
    assert cert["verdict"] == "refuted"
    assert cert["riccati"][0]["gain_closed_loop"]["hurwitz"] is False
    assert main(["verify", str(out), "--design", str(d)]) == 0
    # the characteristic polynomial by hand: states (x, I, y_f) with kd = 0 -> s^2 + (a + k kp) s + k ki (y_f decoupled)
    a, k, kp, ki = 1.0, 2.0, -2.0, 0.5
    roots = np.roots([1.0, a + k * kp, k * ki])
    assert np.max(roots.real) > 0
    eig = np.linalg.eigvals(np.array(cert["extra"]["A_cl"]))
    assert np.allclose(sorted(eig.real), sorted(list(roots.real) + [-1 / 0.01]), atol=1e-9)


def test_typed_results_summary_pandas_plot(tmp_path):
    import idkit

    _write(tmp_path / "plant.py", FIRST_ORDER)
    d = _write(tmp_path / "d.toml", GENERIC)
    cert = idkit.certify(d, box=False, lmi=False)
    assert "CERTIFIED" in cert.summary() and set(cert.to_pandas()["id"]) == {"closed_loop", "lqr"}
    fig = cert.plot()
    # the plotted eigenvalues are those of the stored closed-loop matrix
    pts = np.concatenate([ln.get_xydata() for ln in fig.axes[-1].lines if ln.get_marker() == "x"])
    ev = np.linalg.eigvals(np.array(cert.data["extra"]["A_cl"]))
    assert len(pts) == 2 * ev.size  # the implemented loop and the LQR's A - B K, the same matrix here
    for z in ev:
        assert np.sum(np.hypot(pts[:, 0] - z.real, pts[:, 1] - z.imag) < 1e-9) == 2
    sims = idkit.simulate(d)
    (run, res), = sims
    assert run.label == "lqr" and "lqr" in sims.summary() and "e RMSE" in sims.summary()
    df = sims.to_pandas()
    assert df.loc["lqr", "e_rmse"] == pytest.approx(res.metrics["tracking_rmse"]["e"])
    assert sims.plot().axes


def test_generic_on_a_delayed_time_varying_builtin_says_what_it_does_not_prove(tmp_path):
    """strict_feedback (paper 002) has state delays and a cos t disturbance: the certificate is scoped."""
    import idkit

    d = _write(tmp_path / "d.toml", GENERIC.replace('model = "plant.py"', 'model = "strict_feedback"')
               .replace("states = { x = 1.0 }", "states = { x1 = 0.0 }").replace('signal = "x"', 'signal = "x1"')
               .replace("q = [1.0, 10.0]", "q = [10.0, 1.0, 10.0]"))
    cert = idkit.certify(d, box=False, lmi=False)
    scope = cert.data["extra"]["scope_limits"]
    assert any("delay-free" in x for x in scope) and any("time frozen" in x for x in scope)
    assert cert.data["findings"][0].startswith("SCOPE:")
    assert not any("Lyapunov's indirect method" in f for f in cert.data["findings"])
    _write(tmp_path / "plant.py", FIRST_ORDER)
    plain = idkit.certify(_write(tmp_path / "p.toml", GENERIC), box=False, lmi=False)
    assert plain.data["extra"]["scope_limits"] == []


def test_charpoly_and_hurwitz_minors_against_numpy():
    from idkit.certification.conditions import FLOAT
    from idkit.controllers.library import GainPolynomial, PolynomialOps, charpoly_coefficients, hurwitz_determinants

    rng = np.random.default_rng(11)
    stable = 0
    for _ in range(200):
        n = int(rng.integers(1, 6))
        A = rng.normal(size=(n, n)) - rng.uniform(0, 2.5) * np.eye(n)
        c = charpoly_coefficients(A.tolist(), FLOAT)
        assert np.allclose(c, np.poly(A)[1:], rtol=1e-9, atol=1e-9)
        hurwitz = bool(np.all(np.linalg.eigvals(A).real < 0))
        stable += hurwitz
        assert all(d > 0 for d in hurwitz_determinants(c)) == hurwitz
    assert 50 < stable < 150
    # expanded in a gain: det(sI - (A0 + g A1)) at g = 0.7 equals numpy's
    A0, A1 = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    from fractions import Fraction

    Ap = [[GainPolynomial.constant(Fraction(A0[i, j]), 1) + GainPolynomial.variable(0, 1) * Fraction(A1[i, j])
           for j in range(3)] for i in range(3)]
    cp = charpoly_coefficients(Ap, PolynomialOps(1))
    assert np.allclose([p.evaluate([0.7], FLOAT) for p in cp], np.poly(A0 + 0.7 * A1)[1:], rtol=1e-10)


def test_generic_pid_gain_box_against_the_hand_boundary(tmp_path):
    """PID on x' = -a x + k u (a = 1, k = 2): det = s^3 + (1 + 2 kp + 2 kd/tf) s^2/(...) ... checked by eigenvalues."""
    import idkit

    _write(tmp_path / "plant.py", FIRST_ORDER)
    d = _write(tmp_path / "d.toml", GENERIC.replace('kind = "lqr"', 'kind = "pid"\nkp = 0.5\nki = 2.0\nkd = 0.01')
               .replace("q = [1.0, 10.0]\n", "").replace("r = [0.1]\n", ""))
    cert = idkit.certify(d, lmi=False)
    gs = cert.data["gain_set"]
    assert cert.verdict == "certified" and gs["verified"]
    box = gs["box"]
    a, k, tf = 1.0, 2.0, 0.01

    def A(kp, ki, kd):  # states (x, I, y_f), assembled by hand
        return np.array([[-a - k * kp - k * kd / tf, k, k * kd / tf], [-ki, 0, 0], [1 / tf, 0, -1 / tf]])

    import itertools

    for kp, ki, kd in itertools.product(box["kp"], box["ki"], box["kd"]):
        assert np.all(np.linalg.eigvals(A(kp, ki, kd)).real < 0)
    # the faces that conditions bind are where the hand loop loses stability: kp -> -(a + ...)/k, ki -> 0
    assert box["ki"][0] > 0 and np.max(np.linalg.eigvals(A(box["kp"][0], -1e-3, box["kd"][0])).real) > 0
    lo_kp = box["kp"][0]
    assert np.max(np.linalg.eigvals(A(lo_kp - 0.05, box["ki"][1], box["kd"][0])).real) > -1e-9 or lo_kp < -0.45
