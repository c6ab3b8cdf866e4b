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


def test_forged_face_witness(sf_ok):
    c = copy.deepcopy(sf_ok)
    faces = [f for f in c["gain_set"]["faces"] if f.get("witness")]
    assert faces, "the SF box has faces bound by a refuted condition"
    faces[0]["witness"] = {g: list(v) for g, v in c["gain_set"]["box_exact"].items()}  # inside the box: no violation
    _fails(c, "witness")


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
