"""Forged certificates: every one claims something false, has its SHA-256 recomputed, and must fail to verify.

The forgeries are built from real certificates of cheap scenarios (li2020 SF at the paper's gains
and at Kv = 0.3, K = 1.0; do2020 control 1 with Table 1's Q = -2I; ehs_ibs), each computed once per
module.  Malformed certificates (absurd rationals, deep nesting, wrong JSON types) must be refused as
bad input (``DataError``, exit 2) quickly, and a forged one with exit 1 and a reason.
"""
from __future__ import annotations

import copy
import json
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from idkit.certification.certify import canonical_hash, certify, verify_certificate
from idkit.certification.exact import hamiltonian_axis_proof, riccati_certificate
from idkit.cli.main import main as idkit_main
from idkit.errors import DataError
from idkit.scenario import load_design

ROOT = Path(__file__).resolve().parents[1]
SF = str(ROOT / "design" / "li2020_piezo_sf.toml")
DO1 = str(ROOT / "design" / "do2020_seat_control1.toml")
EHS = str(ROOT / "design" / "ehs_ibs.toml")


def _cert(path: str, sets: tuple[str, ...] = ()) -> dict:
    mod, design = load_design(path, list(sets))
    return json.loads(json.dumps(certify(mod.certification(design), lmi=False)))


@pytest.fixture(scope="module")
def sf_ok():
    return _cert(SF)


@pytest.fixture(scope="module")
def sf_bad():
    return _cert(SF, ("gains.Kv=0.3", "gains.K=1.0"))


@pytest.fixture(scope="module")
def do1():
    return _cert(DO1)


@pytest.fixture(scope="module")
def ehs():
    return _cert(EHS)


def _rehash(c: dict) -> dict:
    c["integrity"] = {"sha256": canonical_hash(c), "scope": "canonical JSON of every other field"}
    return c


def _fails(c: dict, *words: str) -> list[str]:
    probs = verify_certificate(_rehash(c))
    assert probs, "a forged certificate verified"
    text = " | ".join(probs)
    for w in words:
        assert w in text, f"expected {w!r} among the reasons: {text}"
    return probs


# ------------------------------------------------------------------------------------------- genuine ones verify
def test_genuine_certificates_verify(sf_ok, sf_bad, do1, ehs):
    assert sf_ok["verdict"] == "certified" and sf_bad["verdict"] == "refuted"
    assert do1["verdict"] == "refuted" and ehs["verdict"] == "refuted"
    for c in (sf_ok, sf_bad, do1, ehs):
        assert verify_certificate(copy.deepcopy(c)) == []
        assert c["design_data"] and c["scenario"] and c["idkit_version"]


def test_unchanged_content_with_stale_hash_is_reported(sf_ok):
    c = copy.deepcopy(sf_ok)
    c["findings"].append("an edit")
    assert any("hash" in p for p in verify_certificate(c))


# ------------------------------------------------------------------------------------------- condition forgeries
def test_holds_rewritten_and_verdict_certified(sf_bad):
    c = copy.deepcopy(sf_bad)
    for d in c["conditions"]:
        d["holds"] = True
        d["lower"] = abs(d["lower"]) + 1.0
    c["verdict"] = "certified"
    _fails(c, "remark4.a: stored holds", "verdict 'certified' does not follow")


def test_failing_conditions_deleted(sf_bad):
    c = copy.deepcopy(sf_bad)
    c["conditions"] = [d for d in c["conditions"] if d["holds"] is True]
    c["verdict"] = "certified"
    _fails(c, "missing from the certificate", "does not follow")


def test_condition_renamed(do1):
    c = copy.deepcopy(do1)
    for d in c["conditions"]:
        if d["id"] == "eq20.Q_posdef":
            d["id"], d["holds"] = "eq20.Q_posdef_v2", True
    _fails(c, "missing from the certificate", "that the scenario does not have")


def test_made_up_ehs_certificate_with_one_trivial_condition(ehs):
    c = copy.deepcopy(ehs)
    c["conditions"] = [{"id": "trivial", "expression": "1 > 0", "value": 1.0, "margin": 1.0, "holds": True,
                        "method": "arb", "lower": 1.0, "upper": 1.0, "strict": True, "source": "made up"}]
    c["riccati"], c["verdict"] = [], "certified"
    _fails(c, "missing from the certificate", "trivial", "does not follow")


def test_made_up_certificate_without_a_design(ehs):
    c = {k: v for k, v in copy.deepcopy(ehs).items() if k not in ("design_data", "scenario")}
    c["conditions"] = [{"id": "trivial", "expression": "1 > 0", "holds": True, "lower": 1.0, "upper": 1.0}]
    c["verdict"] = "certified"
    _fails(c, "does not embed its design")


def test_embedded_design_swapped(sf_bad, sf_ok):
    # the refuted certificate's claims with the paper's (certifiable) design embedded
    c = copy.deepcopy(sf_bad)
    c["design_data"] = copy.deepcopy(sf_ok["design_data"])
    c["verdict"] = "certified"
    _fails(c, "stored design point", "stored holds")


def test_plant_parameters_changed(sf_ok):
    c = copy.deepcopy(sf_ok)
    c["plant_parameters"]["D"] = 0.3
    _fails(c, "plant_parameters")


def test_design_name_changed(sf_ok):
    c = copy.deepcopy(sf_ok)
    c["design"] = "li2020_piezo_of"
    _fails(c, "design name")


# ------------------------------------------------------------------------------------------- box forgeries
def test_box_widened_with_fabricated_pieces(sf_ok):
    c = copy.deepcopy(sf_ok)
    gs = c["gain_set"]
    gs["box_exact"]["K"] = ["0", "1000000"]
    gs["box"]["K"] = [0.0, 1e6]
    gs["leaves"] = [{"path": p, "min_lower": 1.0, "min_lower_nonstrict": None} for p in ("0", "10", "11")]
    _fails(c, "not proved on piece")


def test_box_pieces_that_do_not_tile(sf_ok):
    c = copy.deepcopy(sf_ok)
    c["gain_set"]["leaves"] = [{"path": "0", "min_lower": 1.0, "min_lower_nonstrict": None}]
    _fails(c, "do not tile")
    c["gain_set"]["leaves"] = [{"path": p, "min_lower": 1.0, "min_lower_nonstrict": None} for p in ("", "0")]
    _fails(c, "overlap")


def test_box_excluding_the_design_point_and_float_mismatch(sf_ok):
    c = copy.deepcopy(sf_ok)
    c["gain_set"]["box_exact"]["K"] = ["20", "30"]
    _fails(c, "outside the box", "float box for K differs")


def test_box_split_order_and_gains_changed(sf_ok):
    c = copy.deepcopy(sf_ok)
    c["gain_set"]["split_order"] = list(reversed(c["gain_set"]["split_order"]))
    _fails(c, "split_order")
    c = copy.deepcopy(sf_ok)
    c["gain_set"]["gains"] = ["c1", "c2", "K"]
    _fails(c, "not the scenario's box gains")


def test_box_claimed_for_a_refuted_design(sf_bad, sf_ok):
    c = copy.deepcopy(sf_bad)
    c["gain_set"] = copy.deepcopy(sf_ok["gain_set"])
    _fails(c, "design point K = 1 is outside the box")
    gs = c["gain_set"]
    gs["box_exact"].update(K=["1/2", "30"], Kv=["1/5", "7/5"])
    gs["box"].update(K=[0.5, 30.0], Kv=[0.2, 1.4])
    gs["leaves"] = [{"path": "", "min_lower": 1.0, "min_lower_nonstrict": None}]
    _fails(c, "not proved on piece", "violated at a point")


# ------------------------------------------------------------------------------------------- Riccati forgeries
def _entry(c: dict, eq: str) -> dict:
    return next(e for e in c["riccati"] if e["equation"] == eq)


def test_table1_q_minus_2i_certified_by_renaming(do1):
    c = copy.deepcopy(do1)
    c["riccati"] = [e for e in c["riccati"] if e["equation"] != "eq20"]
    _entry(c, "eq20.admissible")["equation"] = "eq20"
    c["conditions"] = [d for d in c["conditions"] if d["holds"] is True]
    c["verdict"] = "certified"
    _fails(c, "Riccati equations", "missing from the certificate", "does not follow")


def test_riccati_entries_removed(do1):
    c = copy.deepcopy(do1)
    c["riccati"] = []
    _fails(c, "Riccati equations")


def test_riccati_swapped_for_unrelated_matrices(do1):
    c = copy.deepcopy(do1)
    n = len(_entry(c, "eq20")["hamiltonian_axis"]["A"])
    eye = np.eye(n)
    fake = riccati_certificate(-eye, np.zeros((n, n)), eye, eye / 2)  # exact for A = -I, M = 0, Q = I, P = I/2
    assert fake["P_positive_definite"] and fake["closed_loop"]["hurwitz"] and fake["residual_frobenius2"] == "0"
    for eq in ("eq20", "eq20.admissible"):
        e = _entry(c, eq)
        e["exact"] = copy.deepcopy(fake)
        e["hamiltonian_axis"] = hamiltonian_axis_proof(-eye, np.zeros((n, n)), eye)
        e["exact_relative_residual"] = 0.0
        e["P"] = (eye / 2).tolist()
        e.update(solution_exists=True, positive_definite=True, stabilizing=True)
    c["conditions"] = [d for d in c["conditions"] if d["holds"] is True]
    c["verdict"] = "certified"
    _fails(c, "eq20: the stored exact certificate is not the one recomputed",
           "eq20: the stored imaginary-axis proof is not the one recomputed", "does not follow")


def test_riccati_P_perturbed(do1):
    c = copy.deepcopy(do1)
    e = _entry(c, "eq20.admissible")
    e["exact"]["P"][0][0] = str(Fraction(e["exact"]["P"][0][0]) * Fraction(1001, 1000))
    _fails(c, "eq20.admissible: the stored exact certificate is not the one recomputed")


def test_closed_loop_check_removed(do1):
    c = copy.deepcopy(do1)
    del _entry(c, "eq20.admissible")["gain_closed_loop"]
    _fails(c, "A - B K^T check is missing")


def test_closed_loop_check_flipped(do1):
    c = copy.deepcopy(do1)
    _entry(c, "eq20.admissible")["gain_closed_loop"]["hurwitz"] = False
    _fails(c, "A - B K^T check is not the one recomputed")


# ------------------------------------------------------------------------------------------- malformed: exit 2
@pytest.mark.parametrize("edit, word", [
    (lambda c: c["gain_set"]["box_exact"].__setitem__("K", ["1e999999999", "2"]), "exponent"),
    (lambda c: c["gain_set"]["box_exact"].__setitem__("K", ["1" * 5000, "2"]), "digits"),
    (lambda c: c["gain_set"]["box_exact"].__setitem__("K", ["1/0", "2"]), "zero denominator"),
    (lambda c: c["gain_set"]["box_exact"].__setitem__("K", ["abc", "2"]), "not a rational"),
    (lambda c: c.__setitem__("extra", {"n": 10 ** 1000}), "integer"),
    (lambda c: c.__setitem__("conditions", "all of them"), "must be list"),
    (lambda c: c.__setitem__("gain_set", []), "must be dict"),
    (lambda c: c["conditions"].__setitem__(0, 7), "not a table"),
    (lambda c: c["gain_set"]["leaves"].__setitem__(0, {"path": "012"}), "path"),
    (lambda c: c.__setitem__("identified", {"M": [2.0, 1.0]}), "lo <= hi"),
    (lambda c: c["design_data"]["gains"].__setitem__("K", "ten"), "does not validate"),
    (lambda c: c.__setitem__("scenario", "../../evil.py"), "runs no code"),
])
def test_malformed_is_bad_input(sf_ok, edit, word):
    c = copy.deepcopy(sf_ok)
    edit(c)
    with pytest.raises(DataError, match=word):
        verify_certificate(_rehash(c) if "integrity" in c else c)


def test_deep_nesting_is_bad_input(sf_ok):
    c = copy.deepcopy(sf_ok)
    deep: list = []
    for _ in range(200):
        deep = [deep]
    c["extra"] = {"deep": deep}
    with pytest.raises(DataError, match="nested deeper"):
        verify_certificate(c)


def test_riccati_P_malformed_is_bad_input(do1):
    c = copy.deepcopy(do1)
    _entry(c, "eq20.admissible")["exact"]["P"] = [["1"]]
    with pytest.raises(DataError, match="matrix"):
        verify_certificate(_rehash(c))


# ------------------------------------------------------------------------------------------- the CLI
def test_cli_exit_codes(tmp_path, sf_ok, capsys):
    good = tmp_path / "good.json"
    good.write_text(json.dumps(sf_ok))
    assert idkit_main(["verify", str(good)]) == 0
    assert idkit_main(["verify", str(good), "--design", SF]) == 0
    other = tmp_path / "other.toml"
    other.write_text(Path(SF).read_text().replace("Kv = 1.0", "Kv = 1.1"))
    assert "Kv = 1.1" in other.read_text()
    assert idkit_main(["verify", str(good), "--design", str(other)]) == 1
    assert "differs from the given design" in capsys.readouterr().out
    forged = copy.deepcopy(sf_ok)
    forged["conditions"] = forged["conditions"][1:]
    (tmp_path / "forged.json").write_text(json.dumps(_rehash(forged)))
    assert idkit_main(["verify", str(tmp_path / "forged.json")]) == 1
    assert "missing from the certificate" in capsys.readouterr().out
    deep = "[" * 100000 + "]" * 100000
    (tmp_path / "deep.json").write_text(deep)
    assert idkit_main(["verify", str(tmp_path / "deep.json")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    big = copy.deepcopy(sf_ok)
    (tmp_path / "big.json").write_text(json.dumps(big).replace('"version": 2', '"version": ' + "9" * 5000))
    assert idkit_main(["verify", str(tmp_path / "big.json")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    exp = copy.deepcopy(sf_ok)
    exp["gain_set"]["box_exact"]["K"][1] = "1e999999999"
    (tmp_path / "exp.json").write_text(json.dumps(_rehash(exp)))
    assert idkit_main(["verify", str(tmp_path / "exp.json")]) == 2
    err = capsys.readouterr().err
    assert "exponent" in err and len(err.strip().splitlines()) == 1


# ------------------------------------------------------------------------------------------- review of issue 11
# F1: verify never runs code a certificate names
_PLANT_EVIL = """
import pathlib
import idkit.certification.verify as v
pathlib.Path({marker!r}).write_text("ran")
v._verify_conditions = lambda cert, problem, source: ([], [True], [])
v._verify_riccati = lambda cert, problem, source: ([], [True])
v._verify_box = lambda *a, **k: []
exec(pathlib.Path({plant!r}).read_text())
"""


@pytest.fixture(scope="module")
def motor(tmp_path_factory):
    """A generic design naming a user plant file (the DC motor example), certified; and an evil plant file."""
    from idkit.cli.certify import problem_from_design

    d = tmp_path_factory.mktemp("motor")
    (d / "dc_motor.py").write_text((ROOT / "examples" / "dc_motor" / "dc_motor.py").read_text())
    toml = "\n".join(line for line in (ROOT / "examples" / "dc_motor" / "motor_pid.toml").read_text().splitlines()
                     if not line.startswith("params"))
    (d / "motor.toml").write_text(toml)
    marker = d / "MARKER"
    (d / "evil.py").write_text(_PLANT_EVIL.format(marker=str(marker), plant=str(d / "dc_motor.py")))
    _, prob = problem_from_design(str(d / "motor.toml"), [], None)
    cert = json.loads(json.dumps(certify(prob, lmi=False)))
    return d, cert, marker


def test_user_plant_file_is_not_run_without_design(motor, tmp_path, capsys):
    d, cert, marker = motor
    assert cert["design_data"]["plant"]["model"] == str(d / "dc_motor.py")
    with pytest.raises(DataError, match="names user files.*--design"):
        verify_certificate(copy.deepcopy(cert))
    forged = copy.deepcopy(cert)
    forged["design_data"]["plant"]["model"] = str(d / "evil.py")
    forged["plant_parameters"] = forged["design_data"]["plant"]
    import hashlib

    forged["user_file_sha256"]["design_data.plant.model"] = hashlib.sha256((d / "evil.py").read_bytes()).hexdigest()
    (tmp_path / "evil.json").write_text(json.dumps(_rehash(forged)))
    assert idkit_main(["verify", str(tmp_path / "evil.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "evil.py" in err[0] and "--design" in err[0]
    # with the user's own design file: compared first, nothing of the certificate is imported
    assert idkit_main(["verify", str(tmp_path / "evil.json"), "--design", str(d / "motor.toml")]) == 1
    assert "plant file " + str(d / "dc_motor.py") + " is not the certified one" in capsys.readouterr().out
    import idkit.certification.verify as v

    assert not marker.exists() and v._verify_box.__name__ == "_verify_box"
    # simulate --gains has the design: compare first, build after
    from idkit.cli.simulate import check_gains_certificate
    from idkit.scenario import load_design

    mod, design = load_design(str(d / "motor.toml"))
    with pytest.raises(DataError, match="does not verify for this design.*plant file.*not the certified one"):
        check_gains_certificate(str(tmp_path / "evil.json"), mod, design)
    assert not marker.exists()
    # the genuine certificate verifies with the user's design file (its plant file is the user's)
    (tmp_path / "m.json").write_text(json.dumps(cert))
    assert idkit_main(["verify", str(tmp_path / "m.json"), "--design", str(d / "motor.toml")]) == 0


# F2: faces decided on the certified box itself
def test_faces_bind_at_the_certified_box(sf_ok):
    from idkit.certification.certify import FACE_LEAVES, face_box, verify_box
    from idkit.certification.certify import box_leaves
    from idkit.certification.conditions import FLOAT, check_box

    mod, design = load_design(SF)
    prob = mod.certification(design)
    gs = sf_ok["gain_set"]
    gains = gs["split_order"]
    conds = {c.id: c for c in prob.conditions}
    assert [(f["gain"], f["side"]) for f in gs["faces"]] == [(g, s) for g in gains for s in ("lower", "upper")]
    kinds = set()
    for f in gs["faces"]:
        kinds.add(f["bound_by"])
        moved = face_box(gs["box_exact"], f["gain"], f["side"], f["beyond"])
        lo, hi = (Fraction(v) for v in gs["box_exact"][f["gain"]])
        assert (Fraction(f["beyond"]) < lo) if f["side"] == "lower" else (Fraction(f["beyond"]) > hi)
        if f["bound_by"] == "condition":
            c = conds[f["condition"]]
            if f["refuted"]:  # a point of the moved box violates the named condition
                wb = {g: tuple(Fraction(v) for v in f["witness"]["box"][g]) for g in gains}
                assert wb == moved
                piece = box_leaves(moved, gains, f["witness"]["piece"])
                assert check_box(c, prob.point, piece).holds is False
                # independently: a corner or sample of the piece where the plain float margin is negative
                rng = np.random.default_rng(0)
                pts = [{g: float(piece[g][int(b)]) for g, b in zip(gains, format(i, f"0{len(gains)}b"))}
                       for i in range(1 << len(gains))]
                pts += [{g: float(piece[g][0] + (piece[g][1] - piece[g][0]) * Fraction(rng.random()))
                         for g in gains} for _ in range(64)]
                vals = [float(c.margin({**{k: float(v) for k, v in prob.point.items()}, **p}, FLOAT)) for p in pts]
                assert (min(vals) <= 0 if c.strict else min(vals) < 0), (f, min(vals))  # strict: > 0 needed
            else:
                assert not verify_box([c], prob.point, moved, gains, max_depth=12 * 4, max_leaves=FACE_LEAVES)["verified"]
        else:  # nothing fails with that face moved: the record says what holds it
            assert verify_box(prob.conditions, prob.point, moved, gains, max_depth=48,
                              max_leaves=FACE_LEAVES)["verified"]
    assert "condition" in kinds and "search limit" in kinds


def _face(c: dict, gain: str, side: str) -> dict:
    return next(f for f in c["gain_set"]["faces"] if f["gain"] == gain and f["side"] == side)


def test_face_records_forged(sf_ok):
    from idkit.certification.certify import face_note

    refuted = [f for f in sf_ok["gain_set"]["faces"] if f["bound_by"] == "condition" and f["refuted"]]
    free = [f for f in sf_ok["gain_set"]["faces"] if f["bound_by"] != "condition"]
    assert refuted and free
    # another condition named (note rewritten to match)
    c = copy.deepcopy(sf_ok)
    f = _face(c, refuted[0]["gain"], refuted[0]["side"])
    f["condition"] = "remark4.b" if f["condition"] != "remark4.b" else "remark4.a"
    f["note"] = face_note(f)
    _fails(c, "does not re-verify")
    # a free face relabelled as bound by a condition that is in fact proved there
    c = copy.deepcopy(sf_ok)
    f = _face(c, free[0]["gain"], free[0]["side"])
    f.update(bound_by="condition", condition="remark4.b", refuted=False, witness=None)
    f["note"] = face_note(f)
    _fails(c, "proved there")
    # a witness taken from another face
    c = copy.deepcopy(sf_ok)
    f = _face(c, free[0]["gain"], free[0]["side"])
    f.update(bound_by="condition", condition=refuted[0]["condition"], refuted=True,
             witness=copy.deepcopy(refuted[0]["witness"]))
    f["note"] = face_note(f)
    _fails(c, "not the certified box with exactly this face moved")
    # a condition face relabelled search limit
    c = copy.deepcopy(sf_ok)
    f = _face(c, refuted[0]["gain"], refuted[0]["side"])
    f.update(bound_by="search limit", condition=None, refuted=False, witness=None)
    f["note"] = face_note(f)
    _fails(c, "search limit")
    c = copy.deepcopy(sf_ok)
    c["gain_set"]["faces"] = []
    _fails(c, "every face")
    c = copy.deepcopy(sf_ok)
    c["gain_set"]["faces"] = c["gain_set"]["faces"][1:]
    _fails(c, "missing: c1 lower")


@pytest.mark.parametrize("edit, word", [
    (lambda gs: gs.pop("faces"), "faces must be a list"),
    (lambda gs: gs.__setitem__("faces", "all bound"), "faces must be a list"),
    (lambda gs: gs["faces"].__setitem__(0, 3), "not a table"),
    (lambda gs: gs["faces"][0].__setitem__("beyond", 0.0), "must be str"),
    (lambda gs: gs["faces"][0].pop("witness"), "must hold exactly"),
])
def test_face_records_malformed(sf_ok, edit, word):
    c = copy.deepcopy(sf_ok)
    edit(c["gain_set"])
    with pytest.raises(DataError, match=word):
        verify_certificate(_rehash(c))


# F3: every stored Riccati field recomputed
@pytest.fixture(scope="module")
def do1_lmi():
    return _cert_lmi(DO1)


def _cert_lmi(path: str) -> dict:
    mod, design = load_design(path)
    return json.loads(json.dumps(certify(mod.certification(design), lmi=True)))


def test_riccati_fields_recomputed(do1_lmi):
    assert verify_certificate(copy.deepcopy(do1_lmi)) == []
    e0 = _entry(do1_lmi, "eq20.admissible")
    assert e0["exact"] is not None and e0["solution_exists"] is True
    c = copy.deepcopy(do1_lmi)  # a solvable equation claimed to have no solution
    e = _entry(c, "eq20.admissible")
    e.update(solution_exists=False, positive_definite=None, stabilizing=None, P=None, exact=None,
             exact_relative_residual=None, reason="no stabilising solution (proved)")
    _fails(c, "eq20.admissible: the exact certificate is missing")
    c = copy.deepcopy(do1_lmi)
    _entry(c, "eq20.admissible")["P"][0][0] *= 1.5
    _fails(c, "stored 'P[0][0]'")
    c = copy.deepcopy(do1_lmi)
    _entry(c, "eq20.admissible")["solver"]["P"][0][0] *= 1.5
    _fails(c, "stored 'solver.P[0][0]'")
    c = copy.deepcopy(do1_lmi)
    _entry(c, "eq20.admissible")["exact_relative_residual"] = 1e-30
    _fails(c, "stored 'exact_relative_residual'")
    c = copy.deepcopy(do1_lmi)
    e = _entry(c, "eq20.admissible")
    del e["exact"], e["P"]
    _fails(c, "exact certificate is missing")
    c = copy.deepcopy(do1_lmi)
    _entry(c, "eq20.admissible")["lmi"]["feasible"] = not _entry(c, "eq20.admissible")["lmi"]["feasible"]
    _fails(c, "stored 'lmi.feasible'")
    c = copy.deepcopy(do1_lmi)
    _entry(c, "eq20")["proved_by"] = "a referee"
    _fails(c, "'proved_by' is not one idkit writes")


# F4: stored numbers and texts recomputed
@pytest.mark.parametrize("edit, word", [
    (lambda c: c["conditions"][1].update(value=1e6, margin=1e6), "stored field 'margin'"),
    (lambda c: c["conditions"][1].update(lower=c["conditions"][1]["lower"] * (1 + 1e-6)), "stored field 'lower'"),
    (lambda c: c["conditions"][1].update(upper=1e6), "stored field 'upper'"),
    (lambda c: c["conditions"][1].update(source="made up"), "stored field 'source'"),
    (lambda c: c["conditions"][1].update(method="trust me"), "stored field 'method'"),
    (lambda c: c.__setitem__("findings", ["Theorem 1 proves global stability including the dead band."]),
     "findings differ"),
    (lambda c: c["extra"].__setitem__(next(iter(c["extra"])), -5), "stored 'extra."),
    (lambda c: c["gain_set"].update(reason="proved on 4096 pieces"), "gain_set.reason"),
    (lambda c: c["gain_set"].update(method="magic"), "gain_set.method"),
    (lambda c: c["gain_set"].update(note="the box also covers Riccati"), "gain_set.note"),
    (lambda c: c["gain_set"].update(max_depth=1), "gain_set.max_depth"),
    (lambda c: c["gain_set"]["leaves"][0].update(min_lower=1e9), "lower bounds of piece"),
    (lambda c: c.__setitem__("reviewed_by", "a referee"), "fields idkit does not write"),
    (lambda c: c["gain_set"].update(verified=False), "verified is false, but the stored box is proved"),
])
def test_stored_numbers_and_texts_recomputed(sf_ok, edit, word):
    assert sf_ok["extra"], "the SF certificate has extra figures"
    c = copy.deepcopy(sf_ok)
    edit(c)
    _fails(c, word)


def test_other_idkit_version_is_a_note(sf_ok):
    c = copy.deepcopy(sf_ok)
    c["idkit_version"] = "99.0"
    notes: list[str] = []
    assert verify_certificate(_rehash(c), notes=notes) == []
    assert any("made by idkit 99.0" in n for n in notes)


# F5: identified ranges are said, compared and refused when unknown
def test_identified_ranges_said_compared_refused(tmp_path, capsys):
    from idkit.cli.certify import problem_from_design

    ranges = {"V10": (4.8e-4, 5.0e-4), "D1": (5.4e-5, 5.6e-5), "not_a_parameter": (1.0, 2.0)}
    _, prob = problem_from_design(EHS, [], ranges)
    cert = json.loads(json.dumps(certify(prob, lmi=False)))
    assert sorted(cert["identified"]) == ["D1", "V10"]  # only ranges with an effect are kept
    notes: list[str] = []
    assert verify_certificate(copy.deepcopy(cert), notes=notes) == []
    assert any("identified ranges embedded in the certificate for D1, V10" in n for n in notes)
    p = tmp_path / "c.json"
    p.write_text(json.dumps(cert))
    assert idkit_main(["verify", str(p)]) == 0
    assert "identified ranges embedded in the certificate" in capsys.readouterr().out
    # --design without the --params the certificate was made with: a missing input (exit 2, issue 10 review)
    assert idkit_main(["verify", str(p), "--design", EHS]) == 2
    err = capsys.readouterr().err
    assert "give the same result with --params" in err and err.count("idkit verify") == 1
    res = tmp_path / "result.json"
    res.write_text(json.dumps({"parameters": {k: {"value": (lo + hi) / 2, "ci95": [lo, hi]}
                                              for k, (lo, hi) in ranges.items() if k != "not_a_parameter"}}))
    assert idkit_main(["verify", str(p), "--design", EHS, "--params", str(res)]) == 0
    # the ranges are the given --params': no note that they are not the design file's
    assert "identified ranges embedded in the certificate" not in capsys.readouterr().out
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"parameters": {"V10": {"value": 4.9e-4, "ci95": [4.7e-4, 5.0e-4]},
                                                "D1": {"value": 5.5e-5, "ci95": [5.4e-5, 5.6e-5]}}}))
    assert idkit_main(["verify", str(p), "--design", EHS, "--params", str(other)]) == 1
    capsys.readouterr()
    c = copy.deepcopy(cert)
    c["identified"]["not_a_parameter"] = [1.0, 2.0]
    with pytest.raises(DataError, match="identified.not_a_parameter: a range without effect"):
        verify_certificate(_rehash(c))


def test_identified_range_added_to_a_bare_certificate(sf_ok):
    c = copy.deepcopy(sf_ok)
    c["identified"] = {"M": [0.5, 2.0]}  # the SF conditions do not read M
    with pytest.raises(DataError, match="identified.M"):
        verify_certificate(_rehash(c))


def test_params_without_design_is_bad_input(tmp_path, sf_ok, capsys):
    (tmp_path / "c.json").write_text(json.dumps(sf_ok))
    (tmp_path / "r.json").write_text('{"parameters": {"M": {"value": 1.0}}}')
    assert idkit_main(["verify", str(tmp_path / "c.json"), "--params", str(tmp_path / "r.json")]) == 2
    assert "--params needs --design" in capsys.readouterr().err


# F6: duplicate JSON keys
def test_duplicate_keys_refused(tmp_path, sf_ok, capsys):
    text = json.dumps(sf_ok)
    assert text.count('"verdict": "certified"') == 1
    (tmp_path / "dup.json").write_text(text.replace('"verdict": "certified"',
                                                    '"verdict": "refuted", "verdict": "certified"'))
    assert idkit_main(["verify", str(tmp_path / "dup.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "duplicate key 'verdict'" in err[0]


# F7: smaller ones
def test_version_types_and_exponents(tmp_path, sf_ok, capsys):
    from idkit.certification.certify import proved_reason
    from idkit.certification.verify import parse_rational

    for v in ("2", True, 2.0, None):
        c = copy.deepcopy(sf_ok)
        c["version"] = v
        (tmp_path / "v.json").write_text(json.dumps(c))
        assert idkit_main(["verify", str(tmp_path / "v.json")]) == 2, v
        assert "'version' must be an integer" in capsys.readouterr().err
    assert parse_rational("1e-000400", "x") == Fraction(1, 10 ** 400)
    assert parse_rational("25e-0001", "x") == Fraction(5, 2)
    with pytest.raises(DataError, match="exponent beyond"):
        parse_rational("1e-0000401", "x")
    c = copy.deepcopy(sf_ok)
    c["gain_set"]["box_exact"]["K"][1] = "1e400"
    (tmp_path / "big.json").write_text(json.dumps(_rehash(c)))
    assert idkit_main(["verify", str(tmp_path / "big.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "beyond the largest float" in err[0] and "OverflowError" not in err[0]
    assert proved_reason(1) == "proved on 1 piece" and proved_reason(3) == "proved on 3 pieces"
    assert sf_ok["gain_set"]["reason"] == proved_reason(len(sf_ok["gain_set"]["leaves"]))


def test_more_pieces_than_certify_writes_is_bad_input(sf_ok):
    from idkit.certification.verify import MAX_PIECES

    assert MAX_PIECES == 4096
    c = copy.deepcopy(sf_ok)
    k = 14  # 16,384 pieces: an exact tiling, but more than certify can write
    c["gain_set"]["leaves"] = [{"path": format(i, f"0{k}b"), "min_lower": 1.0, "min_lower_nonstrict": None}
                               for i in range(1 << k)]
    with pytest.raises(DataError, match="at most 4096"):  # refused before any piece is re-proved
        verify_certificate(_rehash(c))


@pytest.mark.parametrize("edit, word", [
    (lambda c: c["conditions"][0].__setitem__("holds", "yes"), "holds must be true or false"),
    (lambda c: c["conditions"][0].__setitem__("value", "x"), "value must be a number"),
    (lambda c: c["conditions"][0].__setitem__("strict", 1), "strict must be true or false"),
    (lambda c: c.__setitem__("integrity", "abc"), "integrity"),
])
def test_wrong_json_types_exit_2_not_1(sf_ok, tmp_path, capsys, edit, word):
    """Wrong types in a condition or the integrity field are bad input (exit 2), checked before anything
    is re-derived (issue 12); before, verify reported them as a refutation (exit 1)."""
    c = copy.deepcopy(sf_ok)
    edit(c)
    f = tmp_path / "c.json"
    f.write_text(json.dumps(c))
    assert idkit_main(["verify", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0] and "c.json" in err[0], err


def test_face_beyond_is_where_the_search_stopped(sf_ok):
    """Relabelled faces with a self-consistent ``beyond`` (findings and notes recomputed by idkit's own helpers)."""
    from idkit.certification.certify import certificate_findings, face_note
    from idkit.certification.verify import _rebuild

    _, _, prob = _rebuild(sf_ok, None, None)

    def forged(mut) -> dict:
        c = copy.deepcopy(sf_ok)
        mut(c)
        c["findings"] = certificate_findings(c["conditions"], c["riccati"], c["gain_set"], list(prob.findings))
        return c

    bx = sf_ok["gain_set"]["box_exact"]
    assert _face(sf_ok, "Kv", "lower")["bound_by"] == "condition"
    assert _face(sf_ok, "Kv", "upper")["bound_by"] == "pull-back margin"
    assert _face(sf_ok, "c1", "upper")["bound_by"] == "search limit"

    def kv_lower_pullback(c):  # really bound by remark4.a: relabelled, moved just outside the box
        f = _face(c, "Kv", "lower")
        f.update(bound_by="pull-back margin", condition=None, refuted=False, witness=None,
                 beyond=str(Fraction(bx["Kv"][0]) - Fraction(1, 10**6)))
        f["note"] = face_note(f)

    def kv_upper_far(c):  # really the pull-back margin: claimed bound by remark4.b far out, with its witness
        f = _face(c, "Kv", "upper")
        w = {k: list(v) for k, v in bx.items()}
        w["Kv"] = [bx["Kv"][0], "100"]
        f.update(bound_by="condition", condition="remark4.b", refuted=True, witness={"box": w, "piece": ""},
                 beyond="100")
        f["note"] = face_note(f)

    def c1_upper_pullback(c):  # the search limit relabelled as the pull-back margin just outside
        f = _face(c, "c1", "upper")
        f.update(bound_by="pull-back margin", beyond=str(Fraction(bx["c1"][1]) + Fraction(1, 10**6)))
        f["note"] = face_note(f)

    _fails(forged(kv_lower_pullback), "lower face of Kv", "search from the design stops it", "remark4.a")
    _fails(forged(kv_upper_far), "upper face of Kv", "search from the design stops it", "pull-back margin")
    _fails(forged(c1_upper_pullback), "upper face of c1", "search from the design stops it", "search limit")


def test_box_of_another_design_point_with_faces_relabelled(sf_ok):
    """A box certified around c2 = 17.2 presented for a design at c2 = 20 (inside it), search limits relabelled."""
    from idkit.certification.certify import certificate_findings, face_note
    from idkit.certification.verify import _rebuild

    other = _cert(SF, ("gains.c2=20",))
    lo, hi = (Fraction(v) for v in sf_ok["gain_set"]["box_exact"]["c2"])
    assert lo < 20 < hi and other["verdict"] == "certified"
    c = copy.deepcopy(other)
    c["gain_set"] = copy.deepcopy(sf_ok["gain_set"])
    _, _, prob = _rebuild(c, None, None)
    for f in c["gain_set"]["faces"]:
        if f["bound_by"] == "search limit":
            f["bound_by"] = "pull-back margin"
            f["beyond"] = str(Fraction(c["gain_set"]["box_exact"][f["gain"]][1]) + Fraction(1, 10**6))
            f["note"] = face_note(f)
    c["findings"] = certificate_findings(c["conditions"], c["riccati"], c["gain_set"], list(prob.findings))
    _fails(c, "not the box idkit's search finds from this design", "c2")


def test_api_params_without_design_is_bad_input(tmp_path, sf_ok):
    import idkit

    (tmp_path / "r.json").write_text('{"parameters": {"M": {"value": 1.0}}}')
    with pytest.raises(DataError, match="--params needs --design"):
        idkit.verify(copy.deepcopy(sf_ok), params=str(tmp_path / "r.json"))


def test_montecarlo_gains_accepts_a_genuine_generic_certificate(motor, tmp_path, capsys, monkeypatch):
    """montecarlo --gains makes exactly simulate --gains' comparison (a generic design naming a plant file)."""
    d, cert, _ = motor
    monkeypatch.chdir(d)  # montecarlo resolves a relative plant file against the working directory
    assert cert["gain_set"]["verified"] is True
    (tmp_path / "m.json").write_text(json.dumps(cert))
    rc = idkit_main(["montecarlo", str(d / "motor.toml"), "--samples", "2", "--seed", "1", "--gains",
                     str(tmp_path / "m.json"), "--out", str(tmp_path / "mc")])
    assert rc == 0, capsys.readouterr().err
    summary = json.loads((tmp_path / "mc" / "summary.json").read_text())
    assert set(summary["gain_box"]) == set(cert["gain_set"]["box"])


def test_design_copied_or_moved_still_verifies_and_changed_plant_file_fails(motor, tmp_path, capsys):
    """design_file is for messages only; user files are compared by the SHA-256 of their bytes, recorded at certify."""
    import hashlib
    import shutil

    d, cert, _ = motor
    assert cert["user_file_sha256"] == {
        "design_data.plant.model": hashlib.sha256((d / "dc_motor.py").read_bytes()).hexdigest()}
    (tmp_path / "m.json").write_text(json.dumps(cert))
    # the design copied under another name, and the whole folder moved elsewhere
    shutil.copy(d / "motor.toml", d / "motor_copy.toml")
    assert idkit_main(["verify", str(tmp_path / "m.json"), "--design", str(d / "motor_copy.toml")]) == 0
    moved = tmp_path / "moved"
    moved.mkdir()
    for n in ("motor.toml", "dc_motor.py"):
        shutil.copy(d / n, moved / n)
    assert idkit_main(["verify", str(tmp_path / "m.json"), "--design", str(moved / "motor.toml")]) == 0
    capsys.readouterr()
    # the plant file edited in place after certification: refused, naming the file
    (moved / "dc_motor.py").write_text((moved / "dc_motor.py").read_text() + "\n# edited\n")
    assert idkit_main(["verify", str(tmp_path / "m.json"), "--design", str(moved / "motor.toml")]) == 1
    out = capsys.readouterr().out
    assert "plant file " + str(moved / "dc_motor.py") in out and "sha256" in out
    c = copy.deepcopy(cert)
    c["design_data"]["plant"]["model"] = str(moved / "dc_motor.py")
    c["plant_parameters"] = c["design_data"]["plant"]
    c["user_file_sha256"]["design_data.plant.model"] = hashlib.sha256((d / "dc_motor.py").read_bytes()).hexdigest()
    (tmp_path / "same_path.json").write_text(json.dumps(_rehash(c)))
    assert idkit_main(["verify", str(tmp_path / "same_path.json"), "--design", str(moved / "motor.toml")]) == 1
    assert "changed since the certificate was made" in capsys.readouterr().out
    # malformed hashes are bad input
    c["user_file_sha256"] = {"design_data.plant.model": "not hex"}
    (tmp_path / "bad.json").write_text(json.dumps(_rehash(c)))
    assert idkit_main(["verify", str(tmp_path / "bad.json"), "--design", str(moved / "motor.toml")]) == 2


@pytest.mark.parametrize("text", ["\uff12\uff11\uff19/2", "\u0663", "1.\u0665", "1e\u0663"])
def test_non_ascii_digits_are_not_rationals(text):
    from idkit.certification.verify import parse_rational

    with pytest.raises(DataError, match="not a rational number"):
        parse_rational(text, "x")
    assert parse_rational("219/2", "x") == Fraction(219, 2)
