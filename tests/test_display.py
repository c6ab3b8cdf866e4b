"""Results at home in a notebook: short reprs, ``_repr_html_``, ``.plot()`` returning a Figure, load_result's options."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

import idkit
from idkit.errors import DataError

ROOT = Path(__file__).resolve().parents[1]


def _piezo_result(tmp_path: Path, model_name: str | None = None, options: dict | None = None) -> Path:
    """A hand-written result of piezo_boucwen built with ``input="u"`` (every parameter fixed at nominal but two)."""
    m = idkit.models.get_model("piezo_boucwen", input="u")
    params = {}
    for i, p in enumerate(m.parameters):
        free = i < 2
        params[p.name] = {"value": p.nominal, "std": 0.01 * abs(p.nominal) if free else None,
                          "ci95": [p.nominal - 0.0196 * abs(p.nominal), p.nominal + 0.0196 * abs(p.nominal)]
                          if free else None, "fixed": not free}
    doc = {"model": model_name or m.name, "parameters": params, "x0": [0.0] * len(m.state_names),
           "info": {"options": {"input": "u"} if options is None else options},
           "solver": {"status": "converged", "success": True, "iterations": 3}}
    path = tmp_path / "result.json"
    path.write_text(json.dumps(doc))
    return path


def test_load_result_rebuilds_the_model_with_the_results_build_options(tmp_path):
    path = _piezo_result(tmp_path)
    with pytest.raises(DataError, match="lacks parameter"):  # the default build has u_max and another input
        idkit.load_result(path, idkit.models.get_model("piezo_boucwen"))
    rep = idkit.load_result(path, "piezo_boucwen")  # the name alone: built with info.options
    declared = {p.name: p.unit for p in idkit.models.get_model("piezo_boucwen", input="u").parameters}
    assert set(rep.parameters) == set(declared)
    assert all(rep.parameters[n].unit == u for n, u in declared.items())


def test_bad_json_field_is_called_a_key_not_a_column(tmp_path):
    path = _piezo_result(tmp_path)
    doc = json.loads(path.read_text())
    doc["x0"] = ["a"]
    path.write_text(json.dumps(doc))
    with pytest.raises(DataError) as ei:
        idkit.load_result(path)
    assert "key 'x0'" in str(ei.value) and "column" not in str(ei.value)
    doc["x0"] = [0.0] * 3
    doc["info"]["options"] = "input=u"
    path.write_text(json.dumps(doc))
    with pytest.raises(DataError, match=r"key 'info.options'"):
        idkit.load_result(path, "piezo_boucwen")


def test_identification_report_repr_html_and_plot(tmp_path):
    rep = idkit.load_result(_piezo_result(tmp_path), "piezo_boucwen")
    text = repr(rep)
    assert len(text) < 200 and "2 free of" in text and "accepted" in text
    page = rep._repr_html_()
    for p in rep.parameters.values():  # every estimate is in the table, as pandas formats it
        assert p.name in page and f"{p.value:.6g}" in page
    fig = rep.plot()
    assert isinstance(fig, Figure)
    assert len(fig.axes) == len(rep.intervals)  # one row per free parameter with an interval
    for ax, n in zip(fig.axes, rep.intervals):
        assert n in ax.get_yticklabels()[0].get_text()
    ax = Figure().add_subplot(111)
    assert rep.plot(ax=ax) is ax.figure


def test_html_escapes_what_a_file_says(tmp_path):
    rep = idkit.load_result(_piezo_result(tmp_path, model_name="<script>alert(1)</script>"))
    page = rep._repr_html_()
    assert "<script>" not in page and "&lt;script&gt;" in page
    assert "\n" not in repr(idkit.load_result(_piezo_result(tmp_path, model_name="a\nb")))


def test_prediction_display_and_plot_axes(tmp_path):
    path = _piezo_result(tmp_path)
    pred = idkit.predict("piezo_boucwen", path, ROOT / "data" / "piezo_multisine.csv", fit_x0=False)
    assert "SX" not in repr(pred) and len(repr(pred)) < 200
    df = pred.to_pandas()
    for n in pred.measured:  # the RMSE re-derived from the table
        ref = float(np.sqrt(np.mean((df[f"{n}_measured"] - df[f"{n}_predicted"]) ** 2)))
        assert pred.rmse[n] == pytest.approx(ref, rel=1e-12)
    assert "<table" in pred._repr_html_()
    fig = pred.plot()
    assert isinstance(fig, Figure)
    labels = [ax.get_ylabel() for ax in fig.axes]
    unit = pred.units["x"]
    assert unit and any(lab.startswith("x") and unit in lab for lab in labels)
    err_axes = [ax for ax in fig.axes if ax.get_ylabel().startswith("error")]
    assert len(err_axes) == len(pred.measured)  # each error on an axis of its own
    e = err_axes[0].lines[0].get_ydata()
    n0 = list(pred.measured)[0]
    np.testing.assert_allclose(e, pred.measured[n0] - pred.predicted[n0])
    for ax in fig.axes:  # legends sit outside the data area
        leg = ax.get_legend()
        assert leg is None or leg.get_bbox_to_anchor().x0 >= ax.get_window_extent().x1 - 1
    assert isinstance(pred.plot_residuals(), Figure)


def test_simulations_and_result_reprs_are_short_and_plot_figures():
    sims = idkit.simulate(ROOT / "design" / "sun2018_blf.toml", overrides=["simulation.t_final=2"])
    run, res = sims[0]
    for obj in (sims, run, res, run.controller):
        text = repr(obj)
        assert len(text) < 300 and "SX" not in text, text
    assert "1 run" in repr(sims)
    page = sims._repr_html_()
    assert "<table" in page and run.label in page
    table = sims.metrics_table()
    assert table.loc[run.label].filter(like="rmse e").iloc[0] == pytest.approx(res.metrics["tracking_rmse"]["e"])
    assert "<table" in res._repr_html_() and "30 of" in res._repr_html_()
    for fig in (sims.plot(), sims.plot(["x1", "x2"]), res.plot(), res.plot(["e"], ax=Figure().add_subplot(111))):
        assert isinstance(fig, Figure)
    fig = sims.plot(["x1", "e"])
    assert [ax.get_ylabel().split(" ")[0] for ax in fig.axes[:2]] == ["x1", "e"]
    assert fig.axes[1].get_xlabel() == "t [s]"


def test_cli_predict_png_is_the_pipeline_figure(tmp_path, monkeypatch, capsys):
    """idkit predict's PNG: output axis with its unit, the error on an axis of its own, legends outside."""
    from idkit.cli.main import main as idkit_main
    from idkit.identification import fitplots

    drawn = []
    real_save = fitplots._save
    monkeypatch.setattr(fitplots, "_save", lambda fig, path: (drawn.append(fig), real_save(fig, path))[1])
    res = _piezo_result(tmp_path)
    out = tmp_path / "pred.json"
    assert idkit_main(["predict", "--model", "piezo_boucwen", "--params", str(res), "--data",
                       str(ROOT / "data" / "piezo_multisine.csv"), "--out", str(out)]) == 0
    assert out.with_suffix(".png").stat().st_size > 0 and len(drawn) == 1
    labels = [ax.get_ylabel() for ax in drawn[0].axes]
    assert labels == ["x [m]", "error x [m]"]
    err = drawn[0].axes[1].lines[0].get_ydata()
    data = drawn[0].axes[0].lines
    np.testing.assert_allclose(err, data[0].get_ydata() - data[1].get_ydata())
    assert all(ax.get_legend().get_bbox_to_anchor().x0 >= ax.get_window_extent().x1 - 1 for ax in drawn[0].axes)


def test_residual_figure_has_a_cross_correlation_column_per_input():
    from idkit.reporting.study_plots import plot_residuals

    t = np.linspace(0.0, 1.0, 200)
    rng = np.random.default_rng(1)
    meas = {"y1": rng.normal(size=200), "y2": rng.normal(size=200)}
    pred = {"y1": np.zeros(200), "y2": np.zeros(200)}
    xc = {"lags": list(range(-3, 4)), "values": [0.01] * 7, "bound99": 0.18}
    ana = {n: {"cross_correlation": {"u1": xc, "u2": xc}} for n in meas}
    fig = plot_residuals(t, meas, pred, units={"y1": "m", "y2": "V"}, analysis=ana, cross=True)
    assert len(fig.axes) == 2 * (2 + 2)
    assert fig.axes[0].get_ylabel() == "residual y1 [m]" and fig.axes[4].get_ylabel() == "residual y2 [V]"
    assert "with u2" in fig.axes[3].get_title()
    assert len(plot_residuals(t, meas, pred, analysis=ana).axes) == 4  # without cross: residual and autocorrelation


def test_pipeline_result_display(tmp_path):
    from idkit.pipeline import PipelineResult

    ident = json.loads(_piezo_result(tmp_path).read_text())
    cert = {"verdict": "refuted", "design": "x", "conditions": [{"id": "c1", "expression": "k > 0", "value": -1.0,
                                                                 "holds": False}], "riccati": []}
    res = PipelineResult(tmp_path, tmp_path / "report.md", ident, cert, {"finite": True},
                         {"n": 4, "summary": {"finite": 0.75, "constraints": {}}},
                         {"identify_s": 1.5, "certify_s": 0.5})
    table = res.to_pandas()
    assert list(table.index) == ["identify", "certify", "simulate", "montecarlo"]
    assert table.loc["certify", "outcome"] == "refuted" and table.loc["montecarlo", "outcome"] == "finite 75.0 %"
    assert table.loc["identify", "wall_s"] == 1.5
    assert "certificate refuted" in repr(res) and "4 samples, finite 75.0 %" in res.summary()
    assert "<table" in res._repr_html_() and isinstance(res.plot(), Figure)
    assert res.cert.verdict == "refuted" and not res.cert.conditions_table().loc[0, "holds (rigorous)"]
