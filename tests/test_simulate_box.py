"""``idkit simulate``: step chosen by half-step refinement, certified boxes only, exit codes."""
from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from idkit.certification.certify import canonical_hash, certify
from idkit.cli.main import main as idkit_main
from idkit.cli.simulate import refined_run
from idkit.controller import ControllerBuilder
from idkit.model import ModelBuilder
from idkit.scenario import Run, load_design

ROOT = Path(__file__).resolve().parents[1]
SF = str(ROOT / "design" / "li2020_piezo_sf.toml")


def _stiff_run(lam: float, dt: float, t_final: float = 0.05) -> Run:
    b = ModelBuilder("stiff")
    x = b.state("x", initial=1.0)
    y = b.state("y", initial=0.0)
    u = b.input("u")
    b.ode("x", -lam * x + u)
    b.ode("y", x - y)  # slow state driven by the fast one
    b.output("yo", y)
    plant = b.build()
    cb = ControllerBuilder("zero", plant)
    cb.law("u", ca.SX(0))
    return Run(label="stiff", plant=plant, controller=cb.build(), references={}, t_final=t_final, dt=dt)


def _exact_y(lam: float, t: np.ndarray) -> np.ndarray:
    # x = e^{-lam t}; y' = x - y, y(0) = 0  =>  y = (e^{-t} - e^{-lam t}) / (lam - 1)
    return (np.exp(-t) - np.exp(-lam * t)) / (lam - 1.0)


def test_refinement_finds_a_stable_step_for_a_stiff_run():
    lam = 2.0e4  # RK4 is stable for lam dt < 2.785: dt = 1e-3 diverges, 1.25e-4 (three halvings) does not
    res, rec = refined_run(_stiff_run(lam, 1e-3), compile=False)
    assert rec["reliable"] and res.metrics["integration_reliable"]
    assert rec["dt_used"] * lam < 2.785 and rec["halvings"] >= 3
    y = res.outputs[:, res.output_names.index("yo")]
    assert np.max(np.abs(y - _exact_y(lam, res.time))) < 1e-3 * np.max(np.abs(_exact_y(lam, res.time)))


def test_refinement_reports_unreliable_when_no_step_agrees():
    lam = 1.0e6  # needs dt < 2.8e-6: beyond two halvings of 1e-3
    res, rec = refined_run(_stiff_run(lam, 1e-3), compile=False, max_halvings=2)
    assert rec["reliable"] is False and res.metrics["integration_reliable"] is False
    assert "not finite" in rec["reason"] or "no half-step agreement" in rec["reason"]


def test_refinement_keeps_a_smooth_run_at_the_first_halving():
    res, rec = refined_run(_stiff_run(10.0, 1e-3, t_final=0.5), compile=False)
    assert rec["reliable"] and rec["halvings"] == 1 and rec["dt_used"] == 5e-4
    y = res.outputs[:, res.output_names.index("yo")]
    assert np.max(np.abs(y - _exact_y(10.0, res.time))) < 1e-9


SETS = ["--set", "simulation.t_final=1.0", "--set", "simulation.transient=0.5", "--set", "baselines.pid=false",
        "--set", "baselines.bounded_disturbance=false", "--no-plots"]


@pytest.fixture(scope="module")
def sf_cert(tmp_path_factory):
    mod, design = load_design(SF, [SETS[i + 1] for i in range(0, len(SETS) - 1, 2) if SETS[i] == "--set"])
    cert = json.loads(json.dumps(certify(mod.certification(design), lmi=False)))
    p = tmp_path_factory.mktemp("cert") / "sf.json"
    p.write_text(json.dumps(cert))
    return p, cert


def test_gains_needs_a_certificate_that_verifies_for_this_design(tmp_path, sf_cert, capsys):
    path, cert = sf_cert
    # another design (the paper's 20 s horizon): the embedded design differs -> exit 2, nothing written
    assert idkit_main(["simulate", SF, "--out", str(tmp_path / "a"), "--gains", str(path), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "does not verify for this design" in err and "differs from the given design" in err
    assert not (tmp_path / "a").exists()
    # a forged box (kb1-style: a gain range made negative) with the hash recomputed -> exit 2
    bad = copy.deepcopy(cert)
    bad["gain_set"]["box_exact"]["K"] = ["-1", "0"]
    bad["gain_set"]["box"]["K"] = [-1.0, 0.0]
    bad["integrity"]["sha256"] = canonical_hash(bad)
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    assert idkit_main(["simulate", SF, "--out", str(tmp_path / "b"), "--gains", str(tmp_path / "bad.json"),
                       *SETS]) == 2
    assert "does not verify" in capsys.readouterr().err
    # an unverified box is refused as well
    unv = copy.deepcopy(cert)
    unv["gain_set"]["verified"] = False
    unv["integrity"]["sha256"] = canonical_hash(unv)
    (tmp_path / "unv.json").write_text(json.dumps(unv))
    assert idkit_main(["simulate", SF, "--out", str(tmp_path / "c"), "--gains", str(tmp_path / "unv.json"),
                       *SETS]) == 2
    err = capsys.readouterr().err
    assert "no verified gain box" in err or "verified is false, but the stored box is proved" in err


def test_corner_gains_recorded_and_inside_the_box(tmp_path, sf_cert):
    from fractions import Fraction

    path, cert = sf_cert
    out = tmp_path / "box"
    code = idkit_main(["simulate", SF, "--out", str(out), "--gains", str(path), *SETS])
    m = json.loads((out / "metrics.json").read_text())
    assert code == (0 if m["all_pass"] else 1)
    corners = m["gain_box"]["corners"]
    assert len(corners) == 16 and len({tuple(sorted(c["gains"].items())) for c in corners}) == 16
    for c in corners:
        run = m["runs"][c["label"]]
        assert run["gains"]["K"] == c["gains"]["K"] and "step_refinement" in run
        for g, v in c["gains"].items():
            lo, hi = (Fraction(s) for s in cert["gain_set"]["box_exact"][g])
            assert lo <= Fraction(v) <= hi  # rounded inwards
            assert min(abs(Fraction(v) - lo), abs(Fraction(v) - hi)) < 1e-12 * max(1, abs(float(hi)))
    assert m["failed_runs"] == [k for k, r in m["runs"].items()
                                if not r["integration_reliable"] or any(x["violated"] for x in r["constraints"])]


def test_exit_1_when_a_run_violates_a_constraint(tmp_path, capsys):
    # sun2018's design violates its own |x2| < k_c2 = 1.5 (x2 reaches 1.83): exit 1, outputs written
    out = tmp_path / "sun"
    code = idkit_main(["simulate", str(ROOT / "design" / "sun2018_blf.toml"), "--out", str(out), "--no-plots",
                       "--set", "simulation.t_final=2.0", "--set", "simulation.transient=1.0"])
    assert code == 1 and "violate a constraint" in capsys.readouterr().out
    m = json.loads((out / "metrics.json").read_text())
    assert m["failed_runs"] == ["blf"] and not m["all_pass"]
    assert math.isclose(m["runs"]["blf"]["dt"], 5e-4)
