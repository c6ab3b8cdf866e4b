"""Certification engine: analytic boxes, tampering, CLI exit codes (synthetic scenario)."""
from __future__ import annotations

import copy
import json
import sys
import types
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import pytest

from idkit import scenario as scenario_mod
from idkit.certification.problem import CertificationProblem, RiccatiProblem, records_origin
from idkit.certification.certify import box_leaves, certify, verify_box, verify_certificate
from idkit.cli.main import main as idkit_main
from idkit.certification.conditions import Condition

A2 = np.array([[0.0, 1.0], [0.0, 0.0]])
B2 = np.array([[0.0], [1.0]])

PROD = Condition("prod", "k1*k2 > 1", lambda v, o: v["k1"] * v["k2"] - 1, variables=("k1", "k2"))
POS = Condition("pos", "k1 > 0", lambda v, o: v["k1"], variables=("k1",))


@dataclass(frozen=True)
class _ToyDesign:
    k1: float = 2.0
    k2: float = 2.0
    q: float = 1.0
    riccati: bool = True
    case: str = "lqr"
    c: float = 0.0


LOOSE = [Condition("strict", "k1 k2 > 1", lambda v, o: v["k1"] * v["k2"] - 1),
         Condition("loose", "c >= 0", lambda v, o: v["c"], strict=False)]


def _toy_certification(design, identified=None):
    if design.case == "axis":
        cc = 2 / 0.65**2 - 0.65 / 0.1
        return CertificationProblem("toy", {"k1": design.k1, "k2": design.k2}, [PROD],
                                    riccati=[RiccatiProblem("eq20", A2, cc * B2 @ B2.T, -2 * np.eye(2))])
    if design.case == "loose":
        return CertificationProblem(design="toy", point={"k1": design.k1, "k2": design.k2, "c": design.c},
                                    conditions=LOOSE, box_gains=("k1", "k2"),
                                    box_limits={"k1": (0.0, 10.0), "k2": (0.0, 10.0)})
    ric = [RiccatiProblem("lqr", A2, -B2 @ B2.T, design.q * np.eye(2), closed_loop_B=B2,
                          closed_loop_K=np.array([1.0, 2.0]))]
    return CertificationProblem("toy", {"k1": design.k1, "k2": design.k2}, [PROD, POS], box_gains=("k1", "k2"),
                                box_limits={"k1": (0.0, 10.0), "k2": (0.0, 10.0)},
                                riccati=ric if design.riccati else [],
                                extra={"identified": {k: list(v) for k, v in (identified or {}).items()}})


def _register(mp):
    mod = types.ModuleType("idkit_test_toy_scenario")
    mod.NAME = "toy"
    mod.Design = _ToyDesign
    mod.runs = lambda design: []
    mod.certification = records_origin("toy")(_toy_certification)
    mp.setitem(sys.modules, mod.__name__, mod)
    mp.setitem(scenario_mod.SCENARIOS, "toy", mod.__name__)
    return mod


@pytest.fixture(scope="module")
def toy_module():
    mp = pytest.MonkeyPatch()
    mod = _register(mp)
    yield mod
    mp.undo()


def _problem(toy, **kw):
    return toy.certification(_ToyDesign(**kw))


@pytest.fixture(scope="module")
def cert(toy_module):
    return certify(_problem(toy_module))


def test_certified_and_box_inside_analytic_set(cert):
    assert cert["verdict"] == "certified"
    gs = cert["gain_set"]
    assert gs["verified"]
    (l1, h1), (l2, h2) = gs["box"]["k1"], gs["box"]["k2"]
    # feasible set {k1 k2 > 1} in [0, 10]^2: the box [l1, h1] x [l2, h2] is inside iff l1 l2 > 1
    assert Fraction(gs["box_exact"]["k1"][0]) * Fraction(gs["box_exact"]["k2"][0]) > 1
    assert h1 <= 10 and h2 <= 10 and l1 <= 2 <= h1 and l2 <= 2 <= h2
    # the best box containing (2, 2) is [1, 10]^2 (area 81); require 95 % of it
    assert (h1 - l1) * (h2 - l2) > 0.95 * 81


def test_verify_box_rejects_infeasible_box():
    bad = {"k1": (Fraction(1, 2), Fraction(3)), "k2": (Fraction(1, 2), Fraction(3))}  # (0.5, 0.5) violates
    r = verify_box([PROD], {"k1": 2.0, "k2": 2.0}, bad, ["k1", "k2"], max_depth=20)
    assert not r["verified"]
    ok = {"k1": (Fraction(11, 10), Fraction(3)), "k2": (Fraction(11, 10), Fraction(3))}
    r = verify_box([PROD], {"k1": 2.0, "k2": 2.0}, ok, ["k1", "k2"], max_depth=20)
    assert r["verified"]
    # the pieces tile the box: total area equals the box's
    area = sum((box_leaves(ok, ["k1", "k2"], lf["path"])["k1"][1] - box_leaves(ok, ["k1", "k2"], lf["path"])["k1"][0])
               * (box_leaves(ok, ["k1", "k2"], lf["path"])["k2"][1] - box_leaves(ok, ["k1", "k2"], lf["path"])["k2"][0])
               for lf in r["leaves"])
    assert area == (Fraction(3) - Fraction(11, 10)) ** 2


def test_verify_untampered_roundtrip(cert):
    again = json.loads(json.dumps(cert))
    assert verify_certificate(again) == []
    full = {"k1": 2.0, "k2": 2.0, "q": 1.0, "riccati": True, "case": "lqr", "c": 0.0}
    assert again["scenario"] == "toy" and again["design_data"] == full
    assert verify_certificate(again, design_data=full) == []
    assert any("differs from the given design" in p for p in verify_certificate(again, design_data={**full, "k1": 2.5}))


def test_tampered_P_fails(cert):
    t = copy.deepcopy(cert)
    t["riccati"][0]["exact"]["P"][0][0] = "2"
    t["riccati"][0]["P"][0][0] = 2.0
    from idkit.certification.certify import canonical_hash
    t["integrity"]["sha256"] = canonical_hash(t)  # even with a recomputed hash the exact re-check fails
    probs = verify_certificate(t)
    assert probs and any("lqr" in p for p in probs)


def test_tampered_verdict_fails(cert):
    t = copy.deepcopy(cert)
    t["verdict"] = "refuted"
    assert verify_certificate(t)
    from idkit.certification.certify import canonical_hash
    t["integrity"]["sha256"] = canonical_hash(t)
    assert any("verdict" in p for p in verify_certificate(t))


def test_tampered_box_fails(cert):
    t = copy.deepcopy(cert)
    from idkit.certification.certify import canonical_hash
    t["gain_set"]["leaves"] = [{"path": "0", "min_lower": 1.0, "min_lower_nonstrict": None}]  # half the box
    t["integrity"]["sha256"] = canonical_hash(t)
    assert any("tile" in p for p in verify_certificate(t))
    t["gain_set"]["leaves"] = []
    t["integrity"]["sha256"] = canonical_hash(t)
    assert any("no pieces" in p for p in verify_certificate(t))


def test_refuted_point_and_riccati_findings(toy_module):
    c = certify(_problem(toy_module, k1=0.5, k2=1.0, q=-2.0), lmi=False)
    assert c["verdict"] == "refuted"
    assert c["gain_set"]["box"] is None
    assert any("prod" in f and "fails" in f for f in c["findings"])
    assert verify_certificate(json.loads(json.dumps(c))) == []


def test_no_solution_riccati_is_refuted(toy_module):
    c = certify(_problem(toy_module, case="axis"), box=False)
    assert c["verdict"] == "refuted"
    assert c["riccati"][0]["hamiltonian_axis"]["on_axis"]
    assert any("bounds nothing" in f for f in c["findings"])
    assert verify_certificate(json.loads(json.dumps(c))) == []


# ------------------------------------------------------------------- CLI with a synthetic registered scenario
@pytest.fixture
def toy_scenario(toy_module):
    return toy_module


def test_cli_exit_codes(tmp_path, toy_scenario):
    d = tmp_path / "toy.toml"
    d.write_text('scenario = "toy"\nk1 = 2.0\nk2 = 2.0\n')
    out = tmp_path / "cert.json"
    assert idkit_main(["certify", str(d), "--out", str(out), "--plots", str(tmp_path / "plots")]) == 0
    assert (tmp_path / "plots" / "toy_slice_k1_k2.png").stat().st_size > 1000
    assert idkit_main(["verify", str(out)]) == 0
    # refuted via --set
    out2 = tmp_path / "cert2.json"
    assert idkit_main(["certify", str(d), "--set", "k1=0.1", "--out", str(out2)]) == 1
    # tampered certificate
    c = json.loads(out.read_text())
    c["verdict"] = "refuted"
    out.write_text(json.dumps(c))
    assert idkit_main(["verify", str(out)]) == 1
    # bad input: unknown key, missing file, bad params file
    (tmp_path / "bad.toml").write_text('scenario = "toy"\nk3 = 1.0\n')
    assert idkit_main(["certify", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "x.json")]) == 2
    assert not (tmp_path / "x.json").exists()
    assert idkit_main(["certify", str(tmp_path / "nope.toml")]) == 2
    (tmp_path / "r.json").write_text('{"parameters": {"m": {"value": 1.0, "ci95": [2.0, 1.0]}}}')
    assert idkit_main(["certify", str(d), "--params", str(tmp_path / "r.json")]) == 2
    # good params file reaches the scenario
    (tmp_path / "r2.json").write_text('{"parameters": {"m": {"value": 1.0, "std": 0.1, "ci95": [0.8, 1.2], '
                                      '"fixed": false}}}')
    out3 = tmp_path / "cert3.json"
    assert idkit_main(["certify", str(d), "--params", str(tmp_path / "r2.json"), "--out", str(out3), "--no-box"]) == 0
    assert json.loads(out3.read_text())["extra"]["identified"] == {"m": [0.8, 1.2]}


def test_non_strict_condition_at_zero_margin_verifies(toy_module):
    # k1 k2 > 1 (strict) on the box, and c >= 0 (non-strict) holding with margin exactly 0:
    # the certificate must verify (a zero lower bound proves a non-strict condition)
    cert = json.loads(json.dumps(certify(_problem(toy_module, case="loose"))))
    assert cert["verdict"] == "certified" and cert["gain_set"]["verified"]
    assert verify_certificate(cert) == []
    bad = copy.deepcopy(cert)
    bad["gain_set"]["leaves"][0]["min_lower_nonstrict"] = -1e-3
    assert any("hash" in p for p in verify_certificate(bad))
    # the stored bounds are recomputed too: with the hash recomputed the forged bound is still found
    from idkit.certification.certify import canonical_hash
    bad["integrity"]["sha256"] = canonical_hash(bad)
    assert any("lower bounds of piece" in p for p in verify_certificate(bad))
    # c slightly negative: the design point is refuted
    neg = certify(_problem(toy_module, case="loose", c=-1e-12))
    assert neg["verdict"] == "refuted"


# ------------------------------------------------------------------- dual numbers and the monotone box check
def _fd(f, x, i, h=1e-6):
    xp, xm = list(x), list(x)
    xp[i] += h
    xm[i] -= h
    return (f(xp) - f(xm)) / (2 * h)


@pytest.mark.parametrize("expr", [
    lambda v, o: v[0] ** 3 * v[1] - 2 * v[0] / v[1] + 1,
    lambda v, o: o.sqrt(v[0] * v[1] + 1) - o.exp(-v[0]) * o.log(v[1] + 2),
    lambda v, o: (v[0] + 1) ** 1.5 / (1 + v[1] ** 2) - o.abs(v[0] - 3 * v[1]),
    lambda v, o: o.min(v[0], 2 * v[1]) + o.max(v[0] ** 2, v[1]),
])
def test_dual_derivatives_match_finite_differences(expr):
    import flint
    from idkit.certification.conditions import DUAL, FLOAT, Dual

    rng = np.random.default_rng(0)
    for _ in range(20):
        x = [float(rng.uniform(0.2, 2.0)), float(rng.uniform(0.2, 2.0))]
        with flint.ctx.workprec(256):
            d = expr([Dual.variable(flint.arb(x[0]), 0, 2), Dual.variable(flint.arb(x[1]), 1, 2)], DUAL)
        f = lambda y: float(expr(y, FLOAT))
        assert abs(float(d.v.mid()) - f(x)) < 1e-12 * max(1, abs(f(x)))
        for i in range(2):
            fd = _fd(f, x, i)
            ball = d.d[i][0]
            if abs(x[0] - 3 * x[1]) < 1e-3 or abs(x[0] - 2 * x[1]) < 1e-3 or abs(x[0] ** 2 - x[1]) < 1e-3:
                continue  # at a kink
            assert abs(float(ball.mid()) - fd) < 1e-5 * max(1, abs(fd))


def test_monotone_box_check_is_sound_and_at_least_as_strong_as_plain_intervals():
    from idkit.certification.conditions import FLOAT, check_box, check_box_plain

    conds = [
        Condition("poly", "k1 - k1^2 b/2 - 0.3 k2 > 0", lambda v, o: v["k1"] - v["k1"] ** 2 * v["b"] / 2 - 0.3 * v["k2"]),
        Condition("mins", "min(k1, k2) - 0.5 > 0", lambda v, o: o.min(v["k1"], v["k2"]) - o.const("0.5")),
        Condition("ratio", "sqrt(k2/k1) < 2", lambda v, o: 2 - o.sqrt(v["k2"] / v["k1"])),
        Condition("bump", "(k1 - 1.5)^2 + 0.1 > k2/20", lambda v, o: (v["k1"] - 1.5) ** 2 + o.const("0.1") - v["k2"] / 20),
    ]
    rng = np.random.default_rng(3)
    point = {"k1": 1.0, "k2": 1.0, "b": 0.05}
    n_true = n_false = 0
    for _ in range(60):
        a1, a2 = sorted(rng.uniform(0.3, 3.0, 2))
        b1, b2 = sorted(rng.uniform(0.3, 3.0, 2))
        box = {"k1": (Fraction(a1), Fraction(a2)), "k2": (Fraction(b1), Fraction(b2))}
        for c in conds:
            new, plain = check_box(c, point, box), check_box_plain(c, point, box)
            if plain.holds is True:
                assert new.holds is True
            pts = [{"k1": float(x), "k2": float(y), "b": 0.05}
                   for x, y in zip(rng.uniform(a1, a2, 200), rng.uniform(b1, b2, 200))]
            pts += [{"k1": x, "k2": y, "b": 0.05} for x in (a1, (a1 + a2) / 2, a2) for y in (b1, (b1 + b2) / 2, b2)]
            vals = [float(c.margin(p, FLOAT)) for p in pts]
            if new.holds is True:
                n_true += 1
                assert min(vals) > 0
                assert new.lower <= min(vals) + 1e-12
            elif new.holds is False:
                n_false += 1
                # a point of the box violates (the refutation evaluates a corner or an edge midpoint exactly)
                assert min(vals) <= 1e-9
    assert n_true > 20 and n_false > 20


def test_min_kink_keeps_monotonicity_provable():
    # min(k1, k2) on a box touching 0: monotone in both gains (derivatives in {0, 1}), so the worst
    # corner (0, 0) is evaluated exactly and the strict condition is refuted, not left undecided
    from idkit.certification.conditions import check_box

    c = Condition("kpd", "min(k1, k2) > 0", lambda v, o: o.min(v["k1"], v["k2"]), variables=("k1", "k2"))
    r = check_box(c, {"k1": 1.0, "k2": 1.0}, {"k1": (Fraction(0), Fraction(5)), "k2": (Fraction(0), Fraction(7))})
    assert r.holds is False
    r = check_box(c, {"k1": 1.0, "k2": 1.0}, {"k1": (Fraction(1, 10**6), Fraction(5)), "k2": (Fraction(1, 3), Fraction(7))})
    assert r.holds is True and abs(r.lower - 1e-6) < 1e-12
