"""What users reach for (issue 20): tables in the API, missing samples, preprocessing, CLI options.

The reference is a first-order plant ``x' = -a x + k u``, ``y = x`` under a
zero-order-hold input, whose sampled response is known exactly
(``x_{j+1} = e^{-a dt} x_j + k/a (1 - e^{-a dt}) u_j``): logs are made from
that formula, not by idkit, and the fits are checked against a separate
``scipy.optimize.least_squares`` fit of the same formula.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import least_squares

from idkit.cli.main import main
from idkit.errors import DataError
from idkit.identification import preprocess as pp
from idkit.identification.estimator import identify, make_dataset
from idkit.identification.logs import Log

A_TRUE, K_TRUE, X0_TRUE, DT, N, SIGMA = 3.0, 1.5, 0.4, 0.01, 600, 2e-3

PLANT = '''
from idkit.model import ModelBuilder


def build():
    b = ModelBuilder("decay")
    x = b.state("x")
    u = b.input("u")
    a = b.parameter("a", 2.0, lower=0.1, upper=50.0, scale="log")
    k = b.parameter("k", 1.0, lower=-10, upper=10)
    b.ode("x", -a * x + k * u)
    b.output("y", x)
    return b.build()
'''


_PLANT_FILE: list = []


def _model():
    """The plant of ``PLANT``, loaded as a user's plant file (one declaration for the API and the CLI tests)."""
    import tempfile

    from idkit.models import get_model

    if not _PLANT_FILE:
        path = Path(tempfile.mkdtemp(prefix="idkit_decay_")) / "decay.py"
        path.write_text(PLANT)
        _PLANT_FILE.append(path)
    return get_model(str(_PLANT_FILE[0]))


def _exact(a: float, k: float, x0: float, u: np.ndarray, dt: float = DT) -> np.ndarray:
    """Exact sampled response under a zero-order hold."""
    e = math.exp(-a * dt)
    x = np.empty(u.size)
    x[0] = x0
    for j in range(u.size - 1):
        x[j + 1] = e * x[j] + k / a * (1 - e) * u[j]
    return x


def _signals(seed: int = 0):
    rng = np.random.default_rng(seed)
    t = np.arange(N) * DT
    u = np.repeat(rng.choice([-1.0, 1.0], N // 20), 20)  # a random staircase
    y = _exact(A_TRUE, K_TRUE, X0_TRUE, u) + SIGMA * rng.standard_normal(N)
    return t, u, y


def _reference_fit(u: np.ndarray, y: np.ndarray):
    """scipy least_squares on the exact formula over the samples present; (a, k, x0), their sd."""
    ok = np.isfinite(y)

    def res(th):
        return (_exact(th[0], th[1], th[2], u) - y)[ok]

    sol = least_squares(res, [2.0, 1.0, 0.0], xtol=1e-14, ftol=1e-14, gtol=1e-14)
    J = sol.jac
    s2 = float(sol.fun @ sol.fun) / (ok.sum() - 3)
    return sol.x, np.sqrt(np.diag(s2 * np.linalg.inv(J.T @ J)))


def _fit(data, **kw):
    m = _model()
    return identify(m, make_dataset(m, data, hold="zoh"), starts=1, substeps=8, **kw)


def test_dataframe_array_and_mapping_fit_as_the_log():
    t, u, y = _signals()
    ref = _fit(Log("decay.csv", t, {"u": u, "y": y}))
    frames = [pd.DataFrame({"t": t, "u": u, "y": y}), pd.DataFrame({"u": u, "y": y}, index=pd.Index(t, name="t")),
              np.column_stack([t, u, y]), {"t": t, "u": u, "y": y}]
    for data in frames:
        res = _fit(data)
        assert res.accepted
        np.testing.assert_allclose(res.values, ref.values, rtol=1e-10)
    (a, k, x0), sd = _reference_fit(u, y)
    assert abs(ref.value("a") - a) < 0.02 * sd[0] and abs(ref.value("k") - k) < 0.02 * sd[1]
    np.testing.assert_allclose(ref.std, sd[:2], rtol=0.02)


def test_api_identify_takes_a_dataframe():
    import idkit

    t, u, y = _signals(1)
    m = _model()
    rep = idkit.identify(m, pd.DataFrame({"time": t, "u": u, "y": y}), hold="zoh", time_column="time")
    (a, k, _), sd = _reference_fit(u, y)
    assert abs(rep.values["a"] - a) < 0.05 * sd[0]
    pred = idkit.predict(m, rep, pd.DataFrame({"u": u, "y": y}, index=pd.Index(t)), hold="zoh")
    x0 = least_squares(lambda z: _exact(rep.values["a"], rep.values["k"], z[0], u) - y, [y[0]]).x[0]
    ref = _exact(rep.values["a"], rep.values["k"], x0, u)
    assert pred.rmse["y"] == pytest.approx(float(np.sqrt(np.mean((y - ref) ** 2))), rel=1e-3)


def test_missing_samples_are_masked_out_of_the_cost():
    t, u, y = _signals(2)
    rng = np.random.default_rng(5)
    y = y.copy()
    y[rng.choice(N, N // 8, replace=False)] = np.nan
    y[:3] = np.nan  # the first sample is missing too: x(0) starts at the model default and is fitted
    res = _fit(pd.DataFrame({"t": t, "u": u, "y": y}))
    assert res.accepted, res.verdict["reasons"]
    (a, k, x0), sd = _reference_fit(u, y)
    assert abs(res.value("a") - a) < 0.02 * sd[0] and abs(res.value("k") - k) < 0.02 * sd[1]
    assert abs(res.x0[0] - x0) < 0.02 * sd[2]
    np.testing.assert_allclose(res.std, sd[:2], rtol=0.02)  # s^2 over the samples present
    e = (y - _exact(res.value("a"), res.value("k"), res.x0[0], u))
    assert res.fit["rmse"]["y"] == pytest.approx(float(np.sqrt(np.nanmean(e**2))), rel=1e-4)
    # a missing input is refused, naming the row and the column
    u2 = u.copy()
    u2[17] = np.nan
    with pytest.raises(DataError, match=r"row 18: input u is missing"):
        make_dataset(_model(), pd.DataFrame({"t": t, "u": u2, "y": y}), hold="zoh")


def test_preprocessing_against_closed_forms():
    t = np.arange(4000) * 1e-3
    f_lo, f_hi, fc = 5.0, 150.0, 50.0
    lo, hi = np.sin(2 * np.pi * f_lo * t), np.sin(2 * np.pi * f_hi * t)
    log = Log("s.csv", t, {"lo": lo, "hi": hi, "line": 3.0 + 2.0 * t})
    f = pp.lowpass(log, fc, order=4)
    mid = slice(1000, 3000)  # away from the ends

    def gain(x, ref):
        return float(np.sqrt(np.mean(x[mid] ** 2) / np.mean(ref[mid] ** 2)))

    def h2(f_):  # forward-backward digital Butterworth (bilinear): |H|^2 = 1 / (1 + (tan(pi f/fs)/tan(pi fc/fs))^8)
        return 1.0 / (1.0 + (math.tan(math.pi * f_ * 1e-3) / math.tan(math.pi * fc * 1e-3)) ** 8)

    assert gain(f.columns["lo"], lo) == pytest.approx(h2(f_lo), rel=1e-3)
    assert gain(f.columns["hi"], hi) == pytest.approx(h2(f_hi), rel=2e-2)
    d = pp.detrend(log, "linear", columns=["line"])
    assert np.max(np.abs(d.columns["line"])) < 1e-10
    c = pp.detrend(log, "constant", columns=["line"])
    assert np.mean(c.columns["line"]) == pytest.approx(0.0, abs=1e-12)
    r = pp.resample(log, 4e-3)  # slower: anti-aliased at 0.8 x 125 Hz, the 5 Hz sine passes
    assert r.time[1] - r.time[0] == pytest.approx(4e-3) and r.n == 1000
    # linear interpolation keeps a line; the anti-alias filter does too, away from its end transients
    np.testing.assert_allclose(r.columns["line"][10:-10], 3.0 + 2.0 * r.time[10:-10], atol=1e-8)
    assert np.max(np.abs(r.columns["lo"][50:-50] - np.sin(2 * np.pi * f_lo * r.time[50:-50]))) < 1e-3
    tr = pp.trim(log, 1.0, 2.0)
    assert tr.time[0] == pytest.approx(1.0) and tr.time[-1] == pytest.approx(2.0) and tr.n == 1001
    est, val = pp.split(log, 0.75)
    assert (est.n, val.n) == (3000, 1000) and val.time[0] == pytest.approx(3.0)
    gap = Log("g.csv", t, {"y": np.where(t == t[9], np.nan, lo)})
    with pytest.raises(DataError, match="row 10 is missing"):
        pp.lowpass(gap, fc)
    with pytest.raises(DataError, match="Nyquist"):
        pp.lowpass(log, 600.0)


@pytest.fixture()
def plant_and_log(tmp_path):
    plant = tmp_path / "decay.py"
    plant.write_text(PLANT)
    t, u, y = _signals(3)
    log = tmp_path / "log.csv"
    log.write_text("t,u,y\n" + "".join(f"{a:.17g},{b:.17g},{c:.17g}\n" for a, b, c in zip(t, u, y)))
    return plant, log, (t, u, y)


def test_cli_start_from_max_iter_split_and_progress(plant_and_log, tmp_path, capsys):
    plant, log, (t, u, y) = plant_and_log
    base = ["identify", "--model", str(plant), "--data", str(log), "--hold", "zoh", "--substeps", "8"]
    r1 = tmp_path / "r1.json"
    assert main(base + ["--out", str(r1), "--starts", "3", "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert "identify: start 1/3" in err and "iter " not in err  # a line per start, no iteration table
    # one iteration from the nominal start is not enough; from the earlier result it is
    assert main(base + ["--starts", "1", "--max-iter", "1"]) == 5
    assert "not stationary" in capsys.readouterr().err
    assert main(base + ["--starts", "1", "--max-iter", "3", "--start-from", str(r1), "-v"]) == 0
    assert "  iter " in capsys.readouterr().err  # -v: the iteration table
    r2 = tmp_path / "r2.json"
    assert main(base + ["--split", "0.7", "--out", str(r2)]) == 0
    doc = json.loads(r2.read_text())
    v = doc["validation"][0]
    assert v["samples"] == N - round(0.7 * N) and doc["info"]["samples"] == round(0.7 * N)
    a, k = doc["parameters"]["a"]["value"], doc["parameters"]["k"]["value"]
    # the validation fit, re-derived: the exact response from the best initial state on the held-out part
    tv, uv, yv = t[420:], u[420:], y[420:]
    x0 = least_squares(lambda z: _exact(a, k, z[0], uv) - yv, [yv[0]]).x[0]
    assert v["rmse"]["y"] == pytest.approx(float(np.sqrt(np.mean((_exact(a, k, x0, uv) - yv) ** 2))), rel=1e-3)


def test_cli_predict_set_x0_and_series_csv(plant_and_log, tmp_path):
    plant, log, (t, u, y) = plant_and_log
    out = tmp_path / "pred.json"
    assert main(["predict", "--model", str(plant), "--data", str(log), "--hold", "zoh", "--set", "a=4",
                 "--set", "k=2", "--no-fit-x0", "--x0", "x=0.3", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    series = pd.read_csv(tmp_path / "pred.csv")
    assert list(series.columns) == ["t", "y_predicted", "y_measured", "y_error"]
    ref = _exact(4.0, 2.0, 0.3, u)
    assert np.max(np.abs(series["y_predicted"].to_numpy() - ref)) < 1e-7  # RK4, 8 substeps or more, vs exact
    np.testing.assert_allclose(series["y_measured"], y, rtol=0, atol=0)
    assert doc["rmse"]["y"] == pytest.approx(float(np.sqrt(np.mean((y - ref) ** 2))), rel=1e-6)
    assert doc["x0"] == [0.3] and doc["set"] == {"a": 4.0, "k": 2.0}
    assert main(["predict", "--model", str(plant), "--data", str(log), "--set", "a=-1"]) == 2
    assert main(["predict", "--model", str(plant), "--data", str(log)]) == 2  # neither --params nor --set
