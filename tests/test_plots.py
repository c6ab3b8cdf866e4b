"""Every kind of PNG idkit draws, on cheap cases: not blank, titled, labelled with units, nothing dropped.

"Not blank" is checked twice: in the PNG (enough pixels away from the
background) and on the Figure (each axes shows data spanning at least 2 % of
its view, which catches values near 1e-10 drawn on a 0-to-bound axis).  The
data of the Monte Carlo, fit and residual figures are made here with numpy,
not by idkit.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")

from idkit.reporting import plots as plots_mod  # noqa: E402
from idkit.reporting import slices as slices_mod  # noqa: E402
from idkit.reporting import study_plots as sp  # noqa: E402
from idkit.reporting.style import data_limits, group_by_unit, true_intervals  # noqa: E402
from idkit.reporting.units import label, metric_units, run_units  # noqa: E402
from idkit.scenario import load_design  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def png_not_blank(path: Path, min_fraction: float = 0.02) -> None:
    """The PNG has pixels away from the white background over at least ``min_fraction`` of its area."""
    from matplotlib.image import imread

    img = imread(str(path))[..., :3]
    away = np.any(np.abs(img - 1.0) > 0.08, axis=-1)
    assert away.mean() > min_fraction, f"{path.name}: only {away.mean():.1%} of the pixels are drawn"
    assert img.std() > 0.02, f"{path.name}: no contrast"


def _view_fraction(ax, xs: np.ndarray, ys: np.ndarray) -> float:
    """Largest extent (as a fraction of the view) of the data points inside the view."""
    pts = np.column_stack([np.asarray(xs, float).ravel(), np.asarray(ys, float).ravel()])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if pts.size == 0:
        return 0.0
    to_axes = ax.transData + ax.transAxes.inverted()
    a = to_axes.transform(pts)
    inside = a[np.all((a >= -1e-9) & (a <= 1 + 1e-9), axis=1)]
    if inside.size == 0:
        return 0.0
    return float(max(np.ptp(inside[:, 0]), np.ptp(inside[:, 1])))


def axes_show_data(ax) -> float:
    """How much of ``ax``'s view its data cover (0 when nothing is visible)."""
    from matplotlib.collections import LineCollection, PathCollection, QuadMesh
    from matplotlib.patches import Rectangle

    best = 0.0
    for ln in ax.lines:
        if ln.get_transform() is not ax.transData:
            continue  # axhline / axvline: limits and bounds, not data
        x, y = ln.get_data()
        if len(np.atleast_1d(x)):
            best = max(best, _view_fraction(ax, np.atleast_1d(x), np.atleast_1d(y)))
    bars = [p for p in ax.patches if isinstance(p, Rectangle) and p.get_height() > 0]
    if bars:
        xs = np.array([[p.get_x(), p.get_x() + p.get_width()] for p in bars]).ravel()
        ys = np.array([[0.0, p.get_height()] for p in bars]).ravel()
        best = max(best, _view_fraction(ax, xs, ys))
    for c in ax.collections:
        if isinstance(c, QuadMesh):
            best = max(best, 1.0)
        elif isinstance(c, PathCollection) and len(c.get_offsets()):
            off = np.asarray(c.get_offsets())
            best = max(best, _view_fraction(ax, off[:, 0], off[:, 1]))
        elif isinstance(c, LineCollection):
            seg = [s for s in c.get_segments() if len(s)]
            if seg:
                pts = np.vstack(seg)
                best = max(best, _view_fraction(ax, pts[:, 0], pts[:, 1]))
    return best


def check_figure(fig, min_view: float = 0.02) -> list[str]:
    """A title, every data axes labelled and showing data; returns the y labels."""
    title = fig._suptitle.get_text() if fig._suptitle is not None else ""
    titles = [a.get_title() for a in fig.axes]
    assert title.strip() or all(t.strip() for t in titles), "figure without a title"
    ylabels = []
    for ax in fig.axes:
        ticks = [t.get_text() for t in ax.get_yticklabels() if "[" in t.get_text()]
        if not ax.get_xlabel() and not ax.get_ylabel() and not ticks:
            continue  # e.g. a colour bar
        assert axes_show_data(ax) >= min_view, f"axes {ax.get_ylabel()!r}: data not visible"
        ylabels.append(ax.get_ylabel() or ", ".join(ticks))
    assert ylabels, "no labelled axes"
    return ylabels


def drawn_names(fig) -> list[str]:
    """Curve names of a figure's legends (run suffixes and reference/limit entries left out)."""
    out = []
    for ax in fig.axes:
        if ax.get_legend() is None:
            continue
        for t in ax.get_legend().get_texts():
            s = t.get_text()
            if s.startswith(("transient", "limit", "time over")) or "violates" in s or "(reference)" in s:
                continue
            out.append(s.split(" (")[0])
    return out


@pytest.fixture
def captured(monkeypatch):
    """Figures passed to save_png by the plotting modules, with their paths."""
    got: list[tuple[object, Path]] = []
    from idkit.reporting import style

    def keep(fig, path, dpi=110):
        p = style.save_png(fig, path, dpi=60)
        got.append((fig, p))
        return p

    monkeypatch.setattr(plots_mod, "save_png", keep)
    monkeypatch.setattr(slices_mod, "save_png", keep)
    return got


@pytest.fixture(scope="module")
def sun():
    """sun2018, 6 s: x2 leaves its 1.5 bound in the first 5 s (the transient)."""
    from idkit.simulation.runner import simulate_run

    mod, design = load_design(ROOT / "design" / "sun2018_blf.toml")
    run = dataclasses.replace(mod.runs(design)[0], t_final=6.0, dt=2e-3)
    return mod, design, run, simulate_run(run)


def test_units_of_runs_and_metrics():
    mod, design = load_design(ROOT / "design" / "li2020_piezo_sf.toml")
    run = mod.runs(design)[0]
    u = run_units(run)
    assert u["x1"] == "m" and u["x2"] == "m/s" and u["v"] == "V"
    assert u["e"] == "m"  # error x1 - xd reads x1 only
    assert u["xd"] == "m" and u["xd_d1"] == "m/s"
    assert u["u"] == "V"  # u = sat(v): a signal of the input alone
    mu = metric_units(run)
    assert mu["control_energy"]["v"] == "V^2 s"
    assert mu["tracking_rmse"]["e"] == "m"
    assert label("x1", "m") == "x1 [m]" and label("k", None) == "k"


def test_style_helpers():
    t = np.linspace(0, 1, 11)
    mask = (t > 0.25) & (t < 0.55)
    assert np.allclose(true_intervals(mask, t), [(0.3, 0.5)])
    assert true_intervals(t > 2, t) == [] and np.allclose(true_intervals(t >= 0.9, t), [(0.9, 1.0)])
    lo, hi = data_limits([1e-10, 3e-10])
    assert lo < 1e-10 < 3e-10 < hi and hi - lo < 1e-9  # range from the data, not from 0 or a far bound
    lo, hi = data_limits([1e-11, 1e-9], log=True)
    assert 0 < lo < 1e-11 and hi > 1e-9
    panels = group_by_unit(["a", "b", "c", "d"], {"a": "m", "b": "m", "c": "V", "d": "m"},
                           scale={"a": 1.0, "b": 1e4, "c": 1.0, "d": 2.0})
    names = [n for _, g in panels for n in g]
    assert sorted(names) == ["a", "b", "c", "d"]  # none dropped
    assert ("V", ["c"]) in panels and any(g == ["b"] for _, g in panels)  # b is 1e4 x larger: own panel


def test_plot_runs_every_state_violation_transient(sun, tmp_path, captured):
    mod, design, run, res = sun
    limits = {c["name"]: c["limit"] for c in res.metrics["constraints"]}
    assert res.metrics["constraints"][1]["violated"]  # x2 exceeds 1.5 (the figure must show it)
    outs = {res.label: {n: res.outputs[:, i] for i, n in enumerate(res.output_names)}}
    files = plots_mod.plot_runs([res], outs, ["yr"], limits, tmp_path, runs=[run])
    names = {p.name for p in files}
    assert {"outputs.png", "tracking_error.png", "control_input.png", "states.png"} <= names
    for fig, p in captured:
        png_not_blank(p)
        ylabels = check_figure(fig)
        if p.name == "states.png":
            assert set(run.plant.state_names) <= set(drawn_names(fig))  # every plant state drawn
            labels = [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]
            assert any("violates" in s and "x2" in s for s in labels)
            assert any(s.startswith("limit") for s in labels)
            assert any(s.startswith("transient") for s in labels)
            from matplotlib.backends.backend_agg import FigureCanvasAgg

            canvas = FigureCanvasAgg(fig)
            canvas.draw()
            rend = canvas.get_renderer()
            for ax in fig.axes:  # legend outside the data area
                assert ax.get_legend().get_window_extent(rend).x0 >= ax.get_window_extent(rend).x1 - 1


def test_plot_result_groups_by_unit_and_drops_nothing():
    from idkit.simulation.runner import simulate_run

    mod, design = load_design(ROOT / "design" / "teleop_bnftsmc.toml")
    run = dataclasses.replace(mod.runs(design)[0], t_final=0.05, transient=0.025)
    res = simulate_run(run)
    fig = res.plot(run=run)
    ylabels = check_figure(fig)
    assert sorted(drawn_names(fig)) == sorted(run.plant.state_names)  # all 8, each once
    units = {yl.split("[")[1].rstrip("]") for yl in ylabels}
    assert units == {"rad", "rad/s"}


def test_gain_slices(tmp_path, captured):
    from idkit.certification.certify import certify

    mod, design = load_design(ROOT / "design" / "li2020_piezo_sf.toml")
    prob = mod.certification(design)
    box = certify(prob, lmi=False)["gain_set"]["box"]
    prob = dataclasses.replace(prob, box_gains=("K", "Kv", "c1", "c2"))  # K-Kv first: it has infeasible parts
    files = slices_mod.plot_gain_slices(prob, box, tmp_path, n_grid=30, max_pairs=3)
    assert len(files) == 3 and all(Path(f).exists() for f in files)
    for fig, p in captured:
        png_not_blank(p)
        check_figure(fig)
        ax = fig.axes[0]
        assert ax.get_xscale() == "log" and ax.get_yscale() == "log"  # positive gains spanning decades
        assert ax.get_xlim()[0] > 0 and ax.get_ylim()[0] > 0  # no negative-gain half plot
        a, b = p.stem.split("_slice_")[1].split("_", 1)
        others = [g for g in prob.box_gains if g not in (a, b)]
        assert all(f"{g} = " in ax.get_title() for g in others)  # fixed gains named
        texts = [t.get_text() for t in ax.get_legend().get_texts()]
        assert any(t.startswith("feasible") for t in texts) and any("certified box" in t for t in texts)
    kkv = [fig for fig, p in captured if p.name.endswith("_K_Kv.png")][0]
    texts = [t.get_text() for t in kkv.axes[0].get_legend().get_texts()]
    assert any(t.startswith("infeasible: remark4") for t in texts)  # binding conditions named


def test_monte_carlo_figures_readable_at_1e_10():
    rng = np.random.default_rng(1)
    n = 60
    e_max = 10 ** rng.uniform(-11, -9.3, n)  # like the EHS demo: far below the 1e-3 bound
    mc = {"finite": np.ones(n, bool), "tracking_rmse": {"e": e_max / 2}, "tracking_max_after_transient": {"e": e_max},
          "limits": {"x1": 0.15}, "constraint_max": {"x1": 0.02 + 1e-10 * rng.standard_normal(n)},
          "state_max_abs": {"x1": np.full(n, 0.02)}}
    summary = {"tracking": {"e": {"bound": 1e-3}}}
    units = {"e": "m", "x1": "m", "k3": "-", "l3": "-"}
    fig = sp.plot_mc_histograms(mc, summary, units, "tracking")
    check_figure(fig, min_view=0.3)
    assert fig.axes[0].get_xscale() == "log" and "[m]" in fig.axes[0].get_xlabel()
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert any("off scale" in t for t in legend)  # the far bound is named, not drawn
    fig = sp.plot_mc_histograms(mc, summary, units, "constraints")
    check_figure(fig, min_view=0.3)  # constant-ish values: range from the data
    gains = {"k3": rng.uniform(0.0011, 2.3, n), "l3": rng.uniform(2.0, 1533.0, n)}
    ok = sp.samples_meeting_bounds(mc, summary)
    assert ok.all()
    fig = sp.plot_mc_gains(SimpleNamespace(gains=gains, params={}), ok, {"k3": (0.0011, 2.3), "l3": (2.0, 1533.0)},
                           units)
    check_figure(fig, min_view=0.3)
    ax = fig.axes[0]
    assert any(type(p).__name__ == "Rectangle" and p.get_width() > 2 for p in ax.patches)  # the certified box
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"


def test_identification_figures():
    ident = {"model": "m", "parameters": {
        "V10": {"value": 4.342e-4, "std": 2.4e-6, "ci95": [4.295e-4, 4.39e-4], "fixed": False},
        "beta_e": {"value": 5.34e8, "std": 2.8e6, "ci95": [5.29e8, 5.40e8], "fixed": False},
        "A1": {"value": 1.9e-3, "std": None, "ci95": None, "fixed": True}}}
    fig = sp.plot_identified(ident, {"V10": "m^3", "beta_e": "Pa"})
    check_figure(fig, min_view=0.3)
    ticks = [t.get_text() for ax in fig.axes for t in ax.get_yticklabels()]
    assert ticks == ["V10 [m^3]", "beta_e [Pa]"]  # absolute values, in their units, fixed ones left out
    t = np.linspace(0.0, 2.0, 801)
    meas = {"x": np.sin(3 * t) + 0.01 * np.random.default_rng(2).standard_normal(t.size), "P": 1e5 * np.cos(t)}
    pred = {"x": np.sin(3 * t), "P": 1e5 * np.cos(t) + 50.0}
    fig = sp.plot_fit(t, meas, pred, units={"x": "m", "P": "Pa"}, noise_std={"x": 0.01}, nrmse={"x": 1.4})
    assert [a.get_ylabel() for a in fig.axes] == ["x [m]", "P [Pa]"]
    check_figure(fig, min_view=0.3)
    fig = sp.plot_residuals(t, meas, pred, units={"x": "m", "P": "Pa"})
    check_figure(fig, min_view=0.3)


def test_nominal_figure(sun):
    mod, design, run, res = sun
    fig = sp.plot_nominal(res, run, ["yr"], run_units(run))
    labels = check_figure(fig)
    assert labels[0].startswith("y") and "[-]" in labels[0]


def test_plot_compare_overlays_runs(sun):
    mod, design, run, res = sun
    other = dataclasses.replace(run, label="blf_copy")
    fig = plots_mod.plot_compare([(run, res), (other, res)], ["e", "x2"])
    labels = check_figure(fig)
    assert labels == ["e [-]", "x2 [-]"]
    texts = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "e (blf)" in texts and "e (blf_copy)" in texts


def test_plot_runs_constrained_signal_and_overlay(tmp_path, captured):
    from idkit.simulation.runner import simulate_run

    mod, design = load_design(ROOT / "design" / "li2020_piezo_sf.toml")
    runs = [dataclasses.replace(r, t_final=1.5, transient=0.75) for r in mod.runs(design)[:2]]
    results = [simulate_run(r) for r in runs]
    limits = {c["name"]: c["limit"] for c in results[0].metrics["constraints"]}
    assert limits == {"u": 3.0}  # |u| <= u_max, u = sat(v) is a signal, not a state or input
    outs = {s.label: {n: s.outputs[:, i] for i, n in enumerate(s.output_names)} for s in results}
    files = plots_mod.plot_runs(results, outs, ["xd"], limits, tmp_path, runs=runs)
    assert "constrained_signals.png" in {p.name for p in files}
    for fig, p in captured:
        png_not_blank(p)
        labels = check_figure(fig)
        if p.name == "constrained_signals.png":
            assert labels == ["u [V]"]
            texts = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
            assert "limit |u| <= 3 V" in texts
            assert {f"u ({r.label})" for r in runs} <= set(texts)
        if p.name == "controller_states.png":
            assert set(drawn_names(fig)) == set(runs[0].controller.state_names)  # 5 controller states, none dropped


def test_units_of_a_user_model_and_mixed_errors():
    from types import SimpleNamespace as NS

    from idkit.model import ModelBuilder
    from idkit.reporting.units import unit_of

    b = ModelBuilder("cart")
    p = b.state("p", unit="m")
    v = b.state("v", unit="m/s")
    f = b.input("f", unit="N")
    m = b.parameter("m", 2.0, lower=0.1, unit="kg")
    b.ode("p", v)
    b.ode("v", f / m)
    b.output("y", p, unit="m")
    model = b.build()
    assert unit_of(model, "v") == "m/s" and unit_of(model, "m") == "kg" and unit_of(model, "nothing") is None
    ctrl = NS(gains=[], states=(), reference_names=(), r=None)
    run = NS(plant=model, controller=ctrl, errors={"e_p": p - 1.0, "e_mixed": p + v}, constraints=())
    u = run_units(run)
    assert u["e_p"] == "m" and "e_mixed" not in u  # an error of m and m/s has no unit: none is guessed
