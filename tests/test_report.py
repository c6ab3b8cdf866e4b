"""The design-study report: every image and link it names exists, units and explanations are there.

The report is written from a cheap sun2018 closed loop and a 6-sample Monte
Carlo over gains (simulated by idkit), a hand-written identification result
and a fit made here with numpy; the HTML is parsed with html.parser.
"""
from __future__ import annotations

import dataclasses
from html.parser import HTMLParser
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from idkit.reporting.report import markdown_to_html, pipeline_comments, write_report
from idkit.scenario import load_design

ROOT = Path(__file__).resolve().parents[1]


class _Refs(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.images: list[str] = []
        self.links: list[str] = []
        self.text: list[str] = []
        self.ids: set[str] = set()

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "img":
            self.images.append(a["src"])
        if tag == "a":
            self.links.append(a["href"])

    def handle_data(self, data):
        self.text.append(data)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    from idkit.certification.certify import certify
    from idkit.simulation.montecarlo import Samples, summarize
    from idkit.simulation.runner import simulate_run, simulate_samples

    out = tmp_path_factory.mktemp("report")
    mod, design = load_design(ROOT / "design" / "sun2018_blf.toml")
    run = dataclasses.replace(mod.runs(design)[0], t_final=6.0, dt=2e-3)
    nominal = simulate_run(run)
    cert = certify(mod.certification(design), lmi=False)
    mc_run = dataclasses.replace(run, t_final=5.5)
    gains = {"k1": np.linspace(1.5, 3.0, 6), "k2": np.linspace(3.0, 1.5, 6)}
    metrics = simulate_samples(mc_run, gains=gains)
    summary = summarize(metrics, tracking_bounds={"e": 0.5})
    mc_doc = {"n": 6, "seed": 1, "backend": "local", "chunks": 1, "wall_s": 0.1, "t_final": 5.5,
              "parameters": {"names": [], "mean": [], "cov": [], "source": "covariance", "rejected": 0},
              "gain_box": {"k1": [1.5, 3.0], "k2": [1.5, 3.0]}, "summary": summary}
    ident = {"model": run.plant.name,
             "parameters": {p.name: {"value": p.nominal, "std": 0.01 * abs(p.nominal) or 0.01,
                                     "ci95": [p.nominal - 0.02, p.nominal + 0.02], "fixed": False}
                            for p in run.plant.parameters},
             "fit": {"rmse": {"y": 0.01}, "nrmse_percent": {"y": 80.0}},
             "info": {"data": "log.csv", "samples": 201, "hold": "zoh", "noise_std": {"y": 0.01}},
             "solver": {"status": "converged", "iterations": 5}, "identifiability": {"condition_number": 12.0}}
    t = np.linspace(0.0, 2.0, 201)
    rng = np.random.default_rng(3)
    y = 0.0125 * np.sin(2 * t)  # std ~ 0.0125 ~ noise: a high NRMSE at the noise level
    pred = SimpleNamespace(time=t, measured={"y": y + 0.01 * rng.standard_normal(t.size)}, predicted={"y": y},
                           nrmse_percent={"y": 80.0})
    pipe = out / "study.toml"
    pipe.write_text("[simulate]\nt_final = 6.0   # s: long enough for three periods\n"
                    "[montecarlo]\n# shorter: only the tracking after the transient is asked\nt_final = 5.5\n")
    (out / "certificate.json").write_text("{}")
    md = write_report(out, title="sun2018 study", identification=ident, certificate=cert, run=run, nominal=nominal,
                      montecarlo=mc_doc, mc_metrics=metrics, samples=Samples(6, {}, gains), pipeline_file=str(pipe),
                      prediction=pred)
    return out, md


def test_every_image_and_link_exists(report):
    out, md = report
    html = (out / "report.html").read_text()
    p = _Refs()
    p.feed(html)
    assert len(p.images) >= 6  # identified, fit, residuals, nominal, mc tracking, mc gains
    anchors = [h for h in p.links if h.startswith("#")]
    assert len(anchors) >= 5 and all(h[1:] in p.ids for h in anchors)  # the contents line points at headings
    for src in p.images + [h for h in p.links if not h.startswith("#")]:
        assert "://" not in src
        assert (out / src).exists(), f"{src} named by the report does not exist"
    assert any(h.endswith("docs/reproductions.md") for h in p.links)
    assert "certificate.json" in p.links
    for png in out.glob("*.png"):
        assert png.name in p.images, f"{png.name} is written but not shown"


def test_units_explanations_and_choices(report):
    out, md = report
    text = md.read_text()
    assert "| parameter | unit |" in text and "| error | unit |" in text
    assert "Control energy (integral of u^2 dt): u " in text and " s;" in text  # u is dimensionless: u^2 dt in s
    # one sentence per figure
    figs = [ln for ln in text.splitlines() if ln.startswith("![")]
    sentences = [ln for ln in text.splitlines() if ln.startswith("*Figure (")]
    assert len(sentences) == len(figs) >= 6
    # the NRMSE at the noise level is explained, not left to read as a failed fit
    assert "NRMSE 80 % is not a failed fit" in text
    # the horizons differ and the reason the file gives is quoted
    assert "each sample runs 5.5 s, the nominal run 6 s" in text
    assert "shorter: only the tracking after the transient is asked" in text
    assert "`t_final = 6.0   # s: long enough for three periods`" in text


def test_markdown_links_and_pipeline_comments(tmp_path):
    h = markdown_to_html("See [the docs](docs/x.md) and *this*; `a*b`.\n\n![fig](a.png)\n")
    p = _Refs()
    p.feed(h)
    assert p.links == ["docs/x.md"] and p.images == ["a.png"]
    assert "<em>this</em>" in h
    f = tmp_path / "p.toml"
    f.write_text('[a]\nx = "#not a comment"\ny = 2  # why y\n# two\n# lines\nz = 3\n\nw = 4\n')
    c = pipeline_comments(f)
    assert c == {"a.y": "`y = 2  # why y`", "a.z": "two lines (`z = 3`)"}


def test_tables_carry_units():
    from idkit.reporting.tables import box_table, metrics_table, parameters_table
    from idkit.simulation.runner import simulate_run

    mod, design = load_design(ROOT / "design" / "li2020_piezo_sf.toml")
    run = dataclasses.replace(mod.runs(design)[0], t_final=0.2, transient=0.1)
    res = simulate_run(run)
    df = metrics_table({run.label: res}, runs={run.label: run})
    assert "rmse e [m]" in df.columns and "energy v [V^2 s]" in df.columns
    assert df.loc[run.label, "rmse e [m]"] == pytest.approx(res.metrics["tracking_rmse"]["e"])
    ident = {"parameters": {"M": {"value": 2.0, "std": 0.1, "ci95": [1.8, 2.2], "fixed": False},
                            "n": {"value": 1.0, "std": None, "ci95": None, "fixed": True}}}
    pt = parameters_table(ident, run.plant)
    assert pt.loc["M", "unit"] == "kg" and pt.loc["M", "+- % of estimate"] == pytest.approx(10.0)
    bt = box_table({"gain_set": {"box": {"c1": [0.1, 1.0]}}, "point": {"c1": 0.4}}, {"c1": "1/s"})
    assert bt.loc["c1", "unit"] == "1/s" and bt.loc["c1", "design"] == 0.4
