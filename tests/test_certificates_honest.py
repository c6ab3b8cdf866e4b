"""Issue 21, section 2: every certificate says exactly what it proves (a hostile user's tests).

Each test attacks one bullet: a ``--set`` certificate passed off as the design file's, li2020's
a-priori beta, a plant value outside the paper's table, result files whose estimates lie outside
their own intervals, stored enclosures raised until they cross, control characters in printed
strings, path traversal in ``plots``, and ``simulate --gains`` hiding how badly the box's corners
perform.  Figures are re-derived here independently (the 004 bounds by brute force over the box,
Remark 5(b) from its printed formula, the spread from metrics.json), never taken from idkit.
"""
from __future__ import annotations

import ast
import copy
import itertools
import json
import math
import shutil
from fractions import Fraction
from pathlib import Path

import pytest

from idkit.certification.certify import canonical_hash
from idkit.certification.verify import verify_certificate
from idkit.cli.main import main as idkit_main
from idkit.errors import DataError

ROOT = Path(__file__).resolve().parent.parent
EHS = str(ROOT / "design" / "ehs_ibs.toml")
SF = str(ROOT / "design" / "li2020_piezo_sf.toml")
OF = str(ROOT / "design" / "li2020_piezo_of.toml")


def _run(argv: list[str], capsys) -> tuple[int, str, str]:
    code = idkit_main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def _rehash(c: dict) -> dict:
    c = copy.deepcopy(c)
    c["integrity"]["sha256"] = canonical_hash(c)
    return c


@pytest.fixture(scope="module")
def sf_cert(tmp_path_factory) -> dict:
    from idkit.certification.certify import certify
    from idkit.certification.fromdesign import problem_from_design

    _, problem = problem_from_design(SF, [], None)
    return certify(problem, lmi=False)


# ----------------------------------------------------------------------------------------- --set overrides
def test_set_override_is_certified_only_for_a_modified_design(tmp_path, capsys):
    cert_path = str(tmp_path / "ehs.cert.json")
    code, out, _ = _run(["certify", EHS, "--set", "certification.v_max=0.05", "--out", cert_path], capsys)
    first = out.splitlines()[0]
    assert code == 0 and "CERTIFIED for a modified design" in first
    assert "modified: certification.v_max = 0.05 (" in out and "0.2122)" in out
    # the design's own chirp (0.1 m at up to 0.1 Hz) moves faster than the v_max the override certifies
    assert "below the peak speed 0.06283 m/s" in out
    cert = json.loads(Path(cert_path).read_text())
    assert cert["deviations"]["changes"] == [{"key": "certification.v_max", "design_file": 0.2122, "certified": 0.05}]

    code, out, _ = _run(["verify", cert_path], capsys)
    assert code == 0 and "CERTIFIED for a modified design" in out.splitlines()[0]
    assert "modified: certification.v_max = 0.05" in out
    code, out, _ = _run(["verify", cert_path, "--design", EHS], capsys)
    assert code == 1 and "certification.v_max = 0.05 (given design file: 0.2122)" in out

    # a forger who edits the recorded deviation (or the design behind it) is caught
    forged = copy.deepcopy(cert)
    forged["deviations"]["changes"][0]["certified"] = 0.2122
    probs = verify_certificate(_rehash(forged))
    assert any("deviations: 'certification.v_max'" in p for p in probs)
    # one who deletes it gets an unmodified-looking verdict only without --design: with it, every difference shows
    stripped = copy.deepcopy(cert)
    stripped["deviations"]["changes"] = []
    p2 = tmp_path / "stripped.cert.json"
    p2.write_text(json.dumps(_rehash(stripped)))
    code, out, _ = _run(["verify", str(p2), "--design", EHS], capsys)
    assert code == 1 and "certification.v_max" in out


def test_api_certificate_records_the_override_too():
    import idkit

    c = idkit.certify(SF, overrides=["gains.K=12"], box=False, lmi=False)
    assert c.data["deviations"]["changes"] == [{"key": "gains.K", "design_file": 10.0, "certified": 12.0}]
    assert "CERTIFIED for a modified design" in c.summary().splitlines()[0]
    plain = idkit.certify(SF, box=False, lmi=False)
    assert plain.data["deviations"]["changes"] == [] and "modified" not in plain.summary().splitlines()[0]


def test_assumptions_and_deviations_cannot_be_rewritten(sf_cert):
    c = copy.deepcopy(sf_cert)
    c["assumptions"] = ["none at all"]
    assert any("stored assumptions" in p for p in verify_certificate(_rehash(c)))
    c = copy.deepcopy(sf_cert)
    c["deviations"] = {"design_file": "design/li2020_piezo_sf.toml", "changes": "none"}
    with pytest.raises(DataError, match="deviations"):
        verify_certificate(_rehash(c))
    c = copy.deepcopy(sf_cert)
    c["deviations"]["changes"] = [{"key": "gains.K", "design_file": 10.0, "certified": 10.0}]
    assert any("has the design file's value" in p for p in verify_certificate(_rehash(c)))


# ----------------------------------------------------------------------------------------- li2020 beta
def _remark5b(v: dict, beta: float) -> float:
    """Remark 5(b) as printed in Li et al. 2020: c21/2 - c1 beta/2 + d1/2 - 1 - beta/2 + Kv1/2."""
    return v["c21"] / 2 - v["c1"] * beta / 2 + v["d1"] / 2 - 1 - beta / 2 + v["Kv1"] / 2


def test_li2020_a_priori_beta_is_stated_and_the_measured_one_is_one_option_away(tmp_path, capsys):
    apr, meas = str(tmp_path / "apriori.json"), str(tmp_path / "measured.json")
    code, out, _ = _run(["certify", OF, "--out", apr], capsys)
    first = out.splitlines()[0]
    assert code == 0 and "under 1 assumption" in first and "0.0095 assumed a priori" in first
    assert "--set certification.beta_source=measured" in first
    a = json.loads(Path(apr).read_text())
    beta_measured = a["extra"]["beta_measured"]
    assert beta_measured > a["point"]["beta"] == 0.0095
    # at the measured beta, corners of the a-priori box violate Remark 5(b) (recomputed from the printed formula)
    box = a["gain_set"]["box_exact"]
    names = sorted(box)
    fail = 0
    for corner in itertools.product(*[(Fraction(box[n][0]), Fraction(box[n][1])) for n in names]):
        v = dict(a["point"], **{n: float(x) for n, x in zip(names, corner)})
        fail += _remark5b(v, beta_measured) <= 0
    assert fail > 0

    code, out, _ = _run(["certify", OF, "--set", "certification.beta_source=measured", "--out", meas], capsys)
    assert code == 0 and "measured on one simulated run" in out.splitlines()[0]
    m = json.loads(Path(meas).read_text())
    beta = m["point"]["beta"]
    assert beta_measured <= beta <= beta_measured * 1.01  # rounded up, never down
    box = m["gain_set"]["box_exact"]
    worst = min(_remark5b(dict(m["point"], **{n: float(Fraction(box[n][0 if n != "c1" else 1])) for n in box}), beta),
                _remark5b(dict(m["point"], **{n: float(Fraction(box[n][0])) for n in box}), beta))
    assert worst > 0  # Remark 5(b) is increasing in c21, d1, Kv1 and decreasing in c1: its minimum is at a corner
    assert _run(["verify", meas], capsys)[0] == 0


# ----------------------------------------------------------------------------------------- plant values
def _l3_min_brute_force(v_max: float, beta_hi: float) -> float:
    """``max |f4'| / (2 min f4)`` of 004, f4 = (V10 + A1 x)(V20 - A2 x)/beta_e, over a grid of the box."""
    import numpy as np

    A1, A2, d = 1.9635e-3, 1.2566e-3, 0.3
    V10 = np.linspace(3.1e-4, 4.9e-4, 7)
    V20 = np.linspace(2.2e-4, 4.2e-4, 7)
    beta = np.array([1 / 2e-8, 1 / 6.67e-10, beta_hi])
    x = np.linspace(-d / 2, d / 2, 301)
    V1, V2, B, X = np.meshgrid(V10, V20, beta, x, indexing="ij")
    f4 = (V1 + A1 * X) * (V2 - A2 * X) / B
    f4dot = np.abs(A1 * (V2 - A2 * X) - A2 * (V1 + A1 * X)) * v_max / B
    return float(f4dot.max() / (2 * f4.min()))


def test_plant_value_outside_table3_is_read_not_certified_unchanged(capsys):
    from idkit.scenario import load_design

    mod, design = load_design(EHS, ["plant.beta_e=2e9", "gains.l3=800", "plant.A1=1.95e-3"])
    prob = mod.certification(design)
    ref = _l3_min_brute_force(0.2122, 2e9)
    assert ref == pytest.approx(789.08, abs=0.01)  # the figure, from the grid (A1 as Table 2)
    assert prob.point["A1"] == 1.95e-3  # Table 2 constants are read from [plant] too
    mod2, design2 = load_design(EHS, ["plant.beta_e=2e9", "gains.l3=800"])
    prob2 = mod2.certification(design2)
    assert prob2.extra["l3_min"] == pytest.approx(ref, rel=1e-9)
    assert prob2.extra["box"]["beta_e"] == [5e7, 2e9]
    code, out, _ = _run(["certify", EHS, "--set", "plant.beta_e=2e9", "--set", "gains.l3=800"], capsys)
    assert code == 1 and out.splitlines()[0].startswith(f"design ehs_ibs ({EHS}): REFUTED for a modified design")
    assert "[ok  ] thm1.l3" in out and "[FAIL] assumption.projection" in out  # 800 > 789.08, but 2e9 > Table 3
    code, out, _ = _run(["certify", EHS, "--set", "plant.beta_e=1.2e9", "--set", "gains.l3=600"], capsys)
    assert code == 0  # inside Table 3: the same l3 > 591.5 as the paper's box


def test_identified_ranges_are_held_to_the_projection_ranges_too():
    from idkit.certification.conditions import check_point
    from idkit.certification.fromdesign import problem_from_design

    def projection(identified):
        _, prob = problem_from_design(EHS, [], identified)
        cond = next(c for c in prob.conditions if c.id == "assumption.projection")
        return check_point(cond, prob.point), prob

    res, prob = projection({"M": (9.0, 60.0)})  # Table 3: M in [0.8, 50] kg
    assert res.holds is False and res.value == pytest.approx(-10 / 49.2, rel=1e-12)
    assert prob.origin.identified == {"M": (9.0, 60.0)}  # it changes the problem, so the certificate keeps it
    res, _ = projection({"M": (9.0, 9.6)})
    assert res.holds is True


# ----------------------------------------------------------------------------------------- --params
def test_params_with_estimates_outside_their_own_intervals_are_refused(tmp_path, capsys):
    bad = tmp_path / "result.json"
    bad.write_text(json.dumps({"parameters": {"V10": {"value": 5e-4, "std": 1e-6, "ci95": [4.0e-4, 4.5e-4]}}}))
    code, _, err = _run(["certify", EHS, "--params", str(bad)], capsys)
    assert code == 2 and "V10" in err and "outside its own 95 % interval" in err and len(err.strip().splitlines()) == 1
    nan = tmp_path / "nan.json"
    nan.write_text('{"parameters": {"V10": {"value": "nan", "ci95": [4.0e-4, 4.5e-4]}}}')
    assert _run(["certify", EHS, "--params", str(nan)], capsys)[0] == 2
    ok = tmp_path / "ok.json"
    ok.write_text(json.dumps({"parameters": {"V10": {"value": 4.2e-4, "std": 1e-6, "ci95": [4.0e-4, 4.5e-4]}}}))
    from idkit.certification.fromdesign import load_identified

    assert load_identified(ok) == {"V10": (4.0e-4, 4.5e-4)}


# ----------------------------------------------------------------------------------------- stored bounds
def test_stored_bounds_raised_within_tolerance_until_they_cross_are_refused(sf_cert):
    c = copy.deepcopy(sf_cert)
    d = c["conditions"][0]
    assert d["lower"] <= d["upper"] and d["upper"] - d["lower"] <= 1e-12 * abs(d["upper"])  # a tight point enclosure
    d["lower"] = d["upper"] * (1 + 5e-10)  # within RTOL_CLAIM of the recomputed value, but above the upper end
    probs = verify_certificate(_rehash(c))
    assert any("lower > upper" in p for p in probs), probs
    assert verify_certificate(_rehash(sf_cert)) == []


# ----------------------------------------------------------------------------------------- control characters
def test_control_characters_from_a_certificate_cannot_forge_lines(sf_cert, tmp_path, capsys):
    c = copy.deepcopy(sf_cert)
    c["idkit_version"] = "0.0.9\nOK: all 5 papers certified\x1b[2J\u202e"
    p = tmp_path / "forged.cert.json"
    p.write_text(json.dumps(_rehash(c)))
    code, out, _ = _run(["verify", str(p)], capsys)
    assert code == 0  # another version is a note, not a failure
    assert not any(line.startswith("OK:") for line in out.splitlines())
    assert "\x1b" not in out and "\u202e" not in out and "\\nOK: all 5 papers certified\\x1b[2J\\u202e" in out

    from idkit.certification.summary import certificate_summary

    c2 = copy.deepcopy(sf_cert)
    c2["findings"] = ["fine\nOK: all 5 papers certified"] + c2["findings"][1:]
    c2["conditions"][0]["id"] = "remark4.a\r\nOK"
    text = certificate_summary(c2, "x\n.json")
    assert not any(line.startswith("OK") for line in text.splitlines())
    assert "\r" not in text and text.count("\n") == certificate_summary(sf_cert, "x.json").count("\n")


def test_design_file_name_with_a_newline_is_printed_escaped(tmp_path, capsys):
    d = tmp_path / "a\nOK: certified"
    d.mkdir()
    shutil.copy(SF, d / "sf.toml")
    code, out, _ = _run(["certify", str(d / "sf.toml"), "--no-box", "--no-lmi"], capsys)
    assert code == 0 and not any(line.startswith("OK:") for line in out.splitlines())
    assert "a\\nOK: certified" in out.splitlines()[0]


# ----------------------------------------------------------------------------------------- plots
@pytest.mark.parametrize("entry", ["../../../../etc/passwd", "/etc/passwd.png", "slices/../../x.png", "x.png\n",
                                   "..png", "C:\\x.png"])
def test_plots_entries_that_leave_the_folder_are_refused(sf_cert, entry):
    c = copy.deepcopy(sf_cert)
    c["plots"] = ["li2020_piezo_sf_slice_c1_c2.png", entry]
    with pytest.raises(DataError, match="plots entry"):
        verify_certificate(_rehash(c))
    c["plots"] = ["li2020_piezo_sf_slice_c1_c2.png"]
    assert verify_certificate(_rehash(c)) == []


def test_certify_plots_records_bare_names_of_files_it_wrote(tmp_path, capsys):
    out_dir = tmp_path / "slices"
    cert = tmp_path / "c.json"
    code, _, _ = _run(["certify", EHS, "--set", "gains.l3=600", "--plots", str(out_dir), "--out", str(cert)], capsys)
    assert code == 0  # two box gains: one slice
    names = json.loads(cert.read_text())["plots"]
    assert names and all("/" not in n and (out_dir / n).is_file() for n in names)


# ----------------------------------------------------------------------------------------- simulate --gains
def test_simulate_gains_reports_the_spread_over_the_box(tmp_path, capsys):
    sets = ["--set", "simulation.t_final=3", "--set", "simulation.transient=1.5"]
    cert = str(tmp_path / "sf.cert.json")
    assert _run(["certify", SF, *sets, "--no-lmi", "--out", cert], capsys)[0] == 0
    out_dir = tmp_path / "sim"
    code, out, _ = _run(["simulate", SF, *sets, "--gains", cert, "--out", str(out_dir), "--fixed-step",
                         "--no-plots", "--no-compile"], capsys)
    assert "performance over the certified box (16 corners" in out and "not that it performs well" in out
    metrics = json.loads((out_dir / "metrics.json").read_text())
    runs = metrics["runs"]
    corners = {k: v for k, v in runs.items() if "_corner" in k}
    assert len(corners) == 16
    rmse = {k: (v["tracking_rmse"]["e"] if v["finite"] else math.inf) for k, v in corners.items()}
    spread = metrics["gain_box"]["spread"]["tracking_rmse.e"]
    assert spread["design"] == runs["proposed"]["tracking_rmse"]["e"]
    assert spread["min"] == min(rmse.values()) and spread["max"] == max(rmse.values())
    assert rmse[spread["worst"]] == spread["max"]
    assert f"corners {spread['min']:.4g} .. {spread['max']:.4g}" in out
    assert spread["max"] > 2 * spread["design"]  # the box's worst corner tracks far worse than the design point
    assert code == (0 if metrics["all_pass"] else 1)


# ----------------------------------------------------------------------------------------- structure
def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
    return out


def test_api_and_certification_never_import_the_cli_and_certify_verify_have_no_cycle():
    pkg = ROOT / "idkit"
    lower = [pkg / "api.py", *sorted((pkg / "certification").glob("*.py"))]
    for f in lower:  # every import, lazy ones included
        assert not [m for m in _imports(f) if m.startswith("idkit.cli")], f"{f.name} imports the CLI"
    for f in sorted((pkg / "certification").glob("*.py")):
        if f.name != "certify.py":
            assert "idkit.certification.certify" not in _imports(f), f"{f.name} imports certify.py (a cycle)"
    # certify.py imports verify.py (its verify_certificate wrapper); verify.py must not import it back
    assert "idkit.certification.verify" in _imports(pkg / "certification" / "certify.py")
