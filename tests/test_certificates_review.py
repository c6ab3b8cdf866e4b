"""Issue 21, section 2, second hostile review: what the first round left open.

* certificates made by ``idkit run`` pipelines record their deviations from the design file (design
  overrides and identified values), as ``idkit certify --set`` does;
* the conditions of sun2018, teleop, do2020 and the generic scenario against the plant a design's
  ``[plant]`` table declares: read (re-derived here by hand or by brute force), or stated on the
  verdict line as an assumption;
* every consumer of a result.json (``load_result``) refuses an estimate outside its own 95 % interval;
* forged certificates: printed strings bounded, verdict lines that say what ``verify`` compared.

Reference figures are computed here independently (a plain formula, a grid), never read from idkit.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from idkit.cli.main import main as idkit_main
from idkit.errors import DataError

ROOT = Path(__file__).resolve().parent.parent
SINE = str(ROOT / "design" / "ehs_ibs_sine.toml")
SUN = str(ROOT / "design" / "sun2018_blf.toml")
TELEOP = str(ROOT / "design" / "teleop_bnftsmc.toml")
DO1 = str(ROOT / "design" / "do2020_seat_control1.toml")
DO2 = str(ROOT / "design" / "do2020_seat_control2.toml")


from test_certificates_honest import _rehash, _run  # the first review's helpers (run the CLI, rehash a forgery)


# ----------------------------------------------------------------------------------------- (a) pipelines
def test_pipeline_style_problem_records_overrides_and_identified_values():
    """What run_pipeline does to the design (overrides, identified values into [plant]) is recorded."""
    from idkit.certification.certify import certify
    from idkit.certification.fromdesign import with_file_deviations
    from idkit.certification.verify import verify_certificate
    from idkit.scenario import load_design

    overrides = ["simulation.dt=5e-5", "plant.V10=4.342e-4"]
    mod, design = load_design(SINE, overrides)
    problem = with_file_deviations(mod.certification(design), SINE, overrides=overrides)
    cert = certify(problem, box=False, lmi=False)
    changes = {c["key"]: (c["design_file"], c["certified"]) for c in cert["deviations"]["changes"]}
    assert changes == {"simulation.dt": (1e-5, 5e-5), "plant.V10": (None, 4.342e-4)}
    assert cert["deviations"]["design_file"] == SINE
    assert verify_certificate(cert) == []
    from idkit.certification.summary import verdict_line

    assert "for a modified design (2 values differ" in verdict_line(cert)


@pytest.mark.slow
def test_run_pipeline_certificate_says_modified_design(tmp_path, capsys):
    from test_pipeline import _small

    pipe = _small(tmp_path)
    out = tmp_path / "out"
    assert idkit_main(["run", str(pipe), "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    cert = json.loads((out / "certificate.json").read_text())
    ident = json.loads((out / "identification.json").read_text())
    changes = {c["key"]: c for c in cert["deviations"]["changes"]}
    assert changes["simulation.dt"]["certified"] == 5e-5 and changes["simulation.dt"]["design_file"] == 1e-5
    for k in ("V10", "V20", "D1", "beta_e"):  # identified_into = ["plant", ...]: the estimates became the plant
        assert changes[f"plant.{k}"]["certified"] == ident["parameters"][k]["value"]
    code, text, _ = _run(["verify", str(out / "certificate.json")], capsys)
    assert code == 0 and "for a modified design" in text.splitlines()[0]
    assert f"modified: plant.V10 = {ident['parameters']['V10']['value']!r}" in text


# ----------------------------------------------------------------------------------------- (c) results
def _bad_result(tmp_path: Path, model: str, name: str, value: float, ci: list[float]) -> Path:
    p = tmp_path / "result.json"
    p.write_text(json.dumps({"model": model, "parameters": {name: {"value": value, "std": 1e-6, "ci95": ci}}}))
    return p


def test_load_result_refuses_an_estimate_outside_its_own_interval(tmp_path):
    from idkit.results import load_result

    p = _bad_result(tmp_path, "ehs_pump", "V10", 5e-4, [4.0e-4, 4.5e-4])
    with pytest.raises(DataError, match=r"V10.*outside its own 95 % interval") as e:
        load_result(p)
    assert "\n" not in str(e.value)
    ok = _bad_result(tmp_path, "ehs_pump", "V10", 4.2e-4, [4.0e-4, 4.5e-4])
    assert load_result(ok).parameters["V10"].ci95 == (4.0e-4, 4.5e-4)


def test_simulate_params_refuses_an_estimate_outside_its_own_interval(tmp_path, capsys):
    p = _bad_result(tmp_path, "ehs_pump", "V10", 5e-4, [4.0e-4, 4.5e-4])
    code, out, err = _run(["simulate", SINE, "--params", str(p), "--out", str(tmp_path / "sim")], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "'V10'" in err and "outside its own 95 % interval" in err
    assert not (tmp_path / "sim").exists()


# ----------------------------------------------------------------------------------------- (b) sun2018
def test_sun2018_reads_the_constraints_and_states_the_unknown_constants(tmp_path, capsys):
    """kc1, kc2 come from [plant] (blf.kb1 re-derived by hand); eps, Theta, a21, a22 and x*_10 are assumptions."""
    cert = str(tmp_path / "sun.json")
    sets = ["--set", "plant.kc1=2.0", "--set", "plant.theta1=0.5", "--set", "simulation.t_final=4",
            "--set", "simulation.transient=1", "--no-box", "--no-lmi"]
    code, out, _ = _run(["certify", SUN, *sets, "--out", cert], capsys)
    c = json.loads(Path(cert).read_text())
    kb1 = next(d for d in c["conditions"] if d["id"] == "blf.kb1")
    assert kb1["value"] == pytest.approx(2.0 - 0.5 - 1.0, rel=1e-12)  # kc1 - |y_r| (0.5 cos 2t) - kb1
    first = out.splitlines()[0]
    assert "under 2 assumptions" in first and "eps1 = 0, eps2 = 0, Theta = 0, a21 = 1, a22 = 1" in first
    assert "theta1 = 0.5" in first  # the plant value the constants are not derived from is named
    assert f"x*_10 = max|alpha1| = {c['extra']['alpha1_max']:.4f} is measured on one 4 s simulated run" in first
    assert _run(["verify", cert], capsys)[0] == 0


def test_an_undecided_condition_certificate_is_not_malformed(tmp_path, capsys):
    """a1 = a2 = 0.1 drives the simulated run to infinity: x*_10 is nan, blf.kb2 undecided (holds null)."""
    cert = str(tmp_path / "sun.json")
    sets = ["--set", "gains.a1=0.1", "--set", "gains.a2=0.1", "--set", "gains.gamma=10",
            "--set", "simulation.t_final=2", "--set", "simulation.transient=1", "--no-box", "--no-lmi"]
    code, out, _ = _run(["certify", SUN, *sets, "--out", cert], capsys)
    assert code == 1 and "INCONCLUSIVE" in out.splitlines()[0] and "it diverged" in out.splitlines()[0]
    c = json.loads(Path(cert).read_text())
    assert next(d for d in c["conditions"] if d["id"] == "blf.kb2")["holds"] is None
    code, out, err = _run(["verify", cert], capsys)  # was exit 2: "holds must be true or false", then a TypeError
    assert code == 0 and "INCONCLUSIVE" in out and not err
    forged = _rehash(dict(c, verdict="certified"))
    p = tmp_path / "forged.json"
    p.write_text(json.dumps(forged))
    code, out, _ = _run(["verify", str(p)], capsys)
    assert code == 1 and "does not follow from the recomputed claims ('inconclusive')" in out


# ----------------------------------------------------------------------------------------- (b) teleop
def _arm_eigs(m1: float, m2: float, l1: float, l2: float) -> tuple[float, float]:
    """min and max eigenvalue of a 2-link arm of uniform rods over q2 (a grid), from the textbook M(q)."""
    q2 = np.linspace(0.0, 2 * np.pi, 20001)
    c = np.cos(q2)
    m11 = m1 * l1**2 / 3 + m2 * (l1**2 + l2**2 / 3 + l1 * l2 * c)
    m12 = m2 * (l2**2 / 3 + l1 * l2 * c / 2)
    m22 = np.full_like(c, m2 * l2**2 / 3)
    mean, det = (m11 + m22) / 2, m11 * m22 - m12**2
    rad = np.sqrt(mean**2 - det)
    return float((mean - rad).min()), float((mean + rad).max())


def test_teleop_reads_the_arm_and_states_the_unknown_bounds(tmp_path, capsys):
    cert = str(tmp_path / "t.json")
    sets = ["--set", "plant.m_s=[3.0, 0.5]", "--set", "plant.l_s=[0.7, 0.4]", "--set", "bounds.claim_check=true",
            "--set", "plant.delta_amp=2.0", "--no-box", "--no-lmi"]
    code, out, _ = _run(["certify", TELEOP, *sets, "--out", cert], capsys)
    c = json.loads(Path(cert).read_text())
    lo, hi = _arm_eigs(3.0, 0.5, 0.7, 0.4)
    inertia = next(d for d in c["conditions"] if d["id"] == "prop2.inertia_bounds_s")
    assert 0 < inertia["value"] <= lo  # a rigorous lower bound of Property 2's b_1 for the declared arm
    assert inertia["value"] > 0.5 * lo  # and not a vacuous one
    k_s = min(c["point"]["K_s1"], c["point"]["K_s2"])  # b_s1 uses lambda_max(P) <= trace: at most 2 K / max eig
    assert c["extra"]["b_s1"] <= 2 * k_s / hi * (1 + 1e-12)
    first = out.splitlines()[0]
    assert "under 1 assumption" in first and "alpha_s = (0.5, 0, 0)" in first and "delta_amp = 2 N m" in first
    below = "alpha_s0 = 0.5 is below the plant's disturbance amplitude delta_amp = 2 N m"
    assert any(below in f for f in c["findings"])
    assert _run(["verify", cert], capsys)[0] == 0
    plain = str(tmp_path / "plain.json")  # without the radius conditions nothing rests on alpha or W
    _run(["certify", TELEOP, "--no-box", "--no-lmi", "--out", plain], capsys)
    assert json.loads(Path(plain).read_text())["assumptions"] == []


# ----------------------------------------------------------------------------------------- (b) do2020
@pytest.mark.parametrize("design", [DO1, DO2])
def test_do2020_reads_the_seat_mass_for_the_projection_and_nothing_else_of_the_plant(design, capsys):
    """(20)/(41) live on the error chain A = [[0,1],[0,0]], B = [0;1]: no [plant] value enters them; the
    projection's premise g_min <= g11 = 1/m_s does (re-derived by hand)."""
    from idkit.certification.conditions import check_point
    from idkit.certification.fromdesign import problem_from_design

    adm = "table1.Q=[[2.0, 0.0], [0.0, 2.0]]"

    def problem(*sets):
        return problem_from_design(design, [adm, *sets], None)[1]

    base = problem()
    other = problem("plant.m_s=40.0", "plant.k_s=20000.0", "plant.c_s=50.0", "plant.m_1=90.0", "plant.F_max=300.0")
    for rb, ro in zip(base.riccati, other.riccati):  # the Riccati data do not move with the plant
        assert np.array_equal(rb.A, ro.A) and np.array_equal(rb.M, ro.M) and np.array_equal(rb.Q, ro.Q)
        assert np.array_equal(rb.A, [[0.0, 1.0], [0.0, 0.0]])
    for c in base.conditions:
        vb, vo = check_point(c, base.point).value, check_point(c, other.point).value
        if c.id == "assumption.projection_g":
            assert vb == pytest.approx(1 / 15 - 0.0133333333333, rel=1e-12)
            assert vo == pytest.approx(1 / 40 - 0.0133333333333, rel=1e-12)
        else:
            assert vb == vo, c.id
    heavy = problem("plant.m_s=100.0")
    proj = next(c for c in heavy.conditions if c.id == "assumption.projection_g")
    res = check_point(proj, heavy.point)
    assert res.holds is False and res.value == pytest.approx(1 / 100 - 0.0133333333333, rel=1e-12)


def test_do2020_heavy_seat_is_no_longer_certified(capsys):
    code, out, _ = _run(["certify", DO1, "--set", "table1.Q=[[2.0, 0.0], [0.0, 2.0]]", "--no-box", "--no-lmi"], capsys)
    assert code == 0 and "[ok  ] assumption.projection_g" in out
    code, out, _ = _run(["certify", DO1, "--set", "table1.Q=[[2.0, 0.0], [0.0, 2.0]]", "--set", "plant.m_s=100",
                         "--no-box", "--no-lmi"], capsys)
    assert code == 1 and "REFUTED" in out.splitlines()[0] and "[FAIL] assumption.projection_g" in out


# ----------------------------------------------------------------------------------------- (b) generic
def _motor_design(tmp_path: Path, name: str) -> Path:
    """A copy of the DC motor example ``name`` (and its plant file) with every plant value given, no result."""
    import shutil

    shutil.copy(ROOT / "examples" / "dc_motor" / "dc_motor.py", tmp_path / "dc_motor.py")
    text = (ROOT / "examples" / "dc_motor" / name).read_text().split("[tune]")[0]
    text = text.replace('params = "result.json"', "").replace(
        "values = { R = 2.0, L = 0.05 }", "values = { R = 2.0, L = 0.05, K = 0.1, J = 1e-3, b = 5e-4, Tc = 0.02 }")
    out = tmp_path / name
    out.write_text(text)
    return out


def test_generic_lqr_certificate_reads_the_plant_values(tmp_path, capsys):
    """The closed loop a generic certificate proves is the linearisation at the [plant] values: re-derived by
    hand for the DC motor (operating point, Jacobian) with scipy's CARE for the LQR gain."""
    import scipy.linalg as sl

    design = _motor_design(tmp_path, "motor_lqr.toml")
    cert = str(tmp_path / "c.json")
    code, out, _ = _run(["certify", str(design), "--set", "plant.values.R=3.5", "--out", cert], capsys)
    assert code == 0 and "modified: plant.values.R = 3.5" in out
    c = json.loads(Path(cert).read_text())
    R, L, K, J, b, Tc, w = 3.5, 0.05, 0.1, 1e-3, 5e-4, 0.02, 30.0
    assert c["extra"]["x_op"][0] == pytest.approx((b * w + Tc * math.tanh(w / 0.1)) / K, rel=1e-9)
    assert c["extra"]["u_op"][0] == pytest.approx(R * c["extra"]["x_op"][0] + K * w, rel=1e-9)
    A = np.array([[-R / L, -K / L, 0.0], [K / J, -(b + Tc / 0.1 / math.cosh(w / 0.1) ** 2) / J, 0.0],
                  [0.0, 1.0, 0.0]])
    B = np.array([[1 / L], [0.0], [0.0]])
    P = sl.solve_continuous_are(A, B, np.diag([0.1, 1.0, 400.0]), np.array([[0.05]]))
    k_lqr = B.T @ P / 0.05
    assert np.allclose(c["extra"]["K"], k_lqr, rtol=1e-8)
    assert np.allclose(c["extra"]["A_cl"], A - B @ k_lqr, rtol=1e-8, atol=1e-9)
    assert _run(["verify", cert, "--design", str(design), ], capsys)[0] == 1  # the file says R = 2


# ----------------------------------------------------------------------------------------- forged certificates
@pytest.fixture(scope="module")
def sf_cert_path(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("sf") / "sf.cert.json"
    assert idkit_main(["certify", str(ROOT / "design" / "li2020_piezo_sf.toml"), "--no-lmi", "--out", str(p)]) == 0
    return p


def _write(tmp_path: Path, c: dict, name: str = "forged.json") -> str:
    p = tmp_path / name
    p.write_text(json.dumps(_rehash(c)))
    return str(p)


def test_verify_without_design_does_not_name_the_recorded_file_as_compared(tmp_path, capsys):
    """A forger who empties the recorded deviations must not get a verdict line about the design file."""
    from idkit.certification.certify import certify
    from idkit.certification.fromdesign import problem_from_design
    from idkit.certification.verify import verify_certificate

    sf = str(ROOT / "design" / "li2020_piezo_sf.toml")
    _, prob = problem_from_design(sf, ["gains.K=12"], None)
    c = certify(prob, box=False, lmi=False)
    assert c["deviations"]["changes"] and c["verdict"] == "certified"
    c["deviations"]["changes"] = []  # a modified design passed off as the file's
    forged = _rehash(c)
    assert verify_certificate(forged) == []  # the record cannot be checked without the file
    p = _write(tmp_path, forged)
    code, out, _ = _run(["verify", p], capsys)
    first = out.splitlines()[0]
    assert code == 0 and "CERTIFIED" in first
    assert f"({sf})" not in first  # not stated as the file's verdict
    assert f"recorded against {sf}, not compared here" in first
    code, out, _ = _run(["verify", p, "--design", sf], capsys)
    assert code == 1 and "gains.K = 12.0" in out


@pytest.mark.parametrize("field", ["design_file", "key"])
def test_huge_strings_from_a_certificate_are_printed_cut(sf_cert_path, tmp_path, capsys, field):
    c = json.loads(sf_cert_path.read_text())
    if field == "design_file":
        c["deviations"]["design_file"] = "d" * 99_000 + "\u202e"
    else:
        c["design"] = "x" * 99_000
    code, out, _ = _run(["verify", _write(tmp_path, c)], capsys)
    assert code in (0, 1) and len(out) < 5_000, len(out)
    assert "\u202e" not in out and "more characters" in out


def test_params_that_change_nothing_are_said_to_change_nothing(tmp_path, capsys):
    """sun2018's conditions read no identified range: a --params result was dropped without a word."""
    res = tmp_path / "r.json"
    res.write_text(json.dumps({"parameters": {"theta1": {"value": 0.3, "std": 0.01, "ci95": [0.28, 0.32]}}}))
    cert = tmp_path / "c.json"
    code, out, _ = _run(["certify", SUN, "--params", str(res), "--set", "simulation.t_final=4", "--set",
                         "simulation.transient=1", "--no-box", "--no-lmi", "--out", str(cert)], capsys)
    assert json.loads(cert.read_text())["identified"] is None
    assert f"note: --params {res}: the ranges of theta1 change nothing in this scenario's conditions" in out


def test_a_forged_face_note_is_named_not_reported_as_equal_beyonds(sf_cert_path, tmp_path, capsys):
    c = json.loads(sf_cert_path.read_text())
    c["gain_set"]["faces"][0]["note"] = "\u202e" * 10
    code, out, _ = _run(["verify", _write(tmp_path, c)], capsys)
    assert code == 1 and "stored note differ(s) from the record the search from the design gives" in out
    assert "but the search from the design stops it" not in out  # was: "beyond = 0, but ... at beyond = 0"


def test_the_verdict_line_names_the_identified_ranges_it_rests_on(tmp_path, capsys):
    """A certificate over a result's 95 % intervals (not the paper's Table 3) says so on its verdict line."""
    res = tmp_path / "r.json"
    res.write_text(json.dumps({"parameters": {"V10": {"value": 4.3e-4, "std": 1e-6, "ci95": [4.2e-4, 4.4e-4]},
                                              "beta_e": {"value": 5.3e8, "std": 1e6, "ci95": [5.2e8, 5.4e8]}}}))
    cert = tmp_path / "c.json"
    ehs = str(ROOT / "design" / "ehs_ibs.toml")
    code, out, _ = _run(["certify", ehs, "--params", str(res), "--no-box", "--no-lmi", "--out", str(cert)], capsys)
    first = out.splitlines()[0]
    assert f"design ehs_ibs ({ehs}): " in first
    assert "with the identified 95 % ranges of V10, beta_e (--params, not the design's own values)" in first
    code, out, _ = _run(["verify", str(cert)], capsys)
    assert code == 0 and "with the identified 95 % ranges of V10, beta_e" in out.splitlines()[0]
    plain = tmp_path / "p.json"
    _run(["certify", ehs, "--no-box", "--no-lmi", "--out", str(plain)], capsys)
    assert "identified" not in _run(["verify", str(plain)], capsys)[1].splitlines()[0]


def test_generic_verdict_line_says_local_and_delay_free(tmp_path, capsys):
    """A delayed plant was 'CERTIFIED' on the verdict line while only its delay-free linearisation was proved."""
    src = (ROOT / "examples" / "dc_motor" / "dc_motor.py").read_text()
    old = '    b.ode("i", (V - R * i - K * w) / L)'
    assert old in src
    (tmp_path / "dc_delay.py").write_text(src.replace(old, '    wd = b.delayed("omega", 0.05)\n'
                                                           '    b.ode("i", (V - R * i - K * wd) / L)'))
    pid = _motor_design(tmp_path, "motor_pid.toml")
    (tmp_path / "pid_delay.toml").write_text(pid.read_text().replace('"dc_motor.py"', '"dc_delay.py"'))
    code, out, _ = _run(["certify", str(tmp_path / "pid_delay.toml"), "--no-box"], capsys)
    first = out.splitlines()[0]
    assert code == 0 and "CERTIFIED under 2 assumptions" in first
    assert "stability with the delays is NOT proved" in first and "local exponential stability" in first
    code, out, _ = _run(["certify", str(pid), "--no-box"], capsys)
    first = out.splitlines()[0]
    assert code == 0 and "under 1 assumption: the linearisation at the operating point (i = 0.35, omega = 30)" in first


def test_generic_identified_ranges_are_said_to_be_checked_at_corners_only(tmp_path, capsys):
    design = _motor_design(tmp_path, "motor_lqr.toml")
    res = tmp_path / "r.json"
    res.write_text(json.dumps({"model": "dc_motor", "parameters": {
        k: {"value": v, "std": v / 100, "ci95": [0.98 * v, 1.02 * v], "fixed": False}
        for k, v in {"K": 0.1, "J": 1e-3, "b": 5e-4, "Tc": 0.02}.items()}
        | {k: {"value": v, "fixed": True} for k, v in {"R": 2.0, "L": 0.05}.items()}}))
    code, out, _ = _run(["certify", str(design), "--params", str(res)], capsys)
    first = out.splitlines()[0]
    assert code == 0 and "with the identified 95 % ranges of" in first
    assert "the identified ranges of K, J, b, Tc are checked at their corners only, not over the box" in first
