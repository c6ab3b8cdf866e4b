"""Monte Carlo: sampling statistics, the Dask path against the local path, fractions."""
from __future__ import annotations

import io

import numpy as np
import pytest

from idkit.errors import DataError, DesignError
from idkit.simulation.montecarlo import (ProgressBar, RunSpec, Samples, draw_samples,
                              parameter_distribution, run_dask, run_local, split_samples, summarize)

SUN = "design/sun2018_blf.toml"


def _result(cov: np.ndarray | None = None) -> dict:
    params = {"theta1": {"value": 0.1, "std": 0.01, "ci95": [0.08, 0.12], "fixed": False},
              "theta2": {"value": 0.2, "std": 0.03, "ci95": [0.14, 0.26], "fixed": False},
              "d_amp": {"value": 0.2, "std": None, "ci95": None, "fixed": True}}
    out = {"model": "strict_feedback", "parameters": params}
    if cov is not None:
        out["covariance"] = {"names": ["theta1", "theta2"], "matrix": cov.tolist()}
    return out


def test_samples_match_covariance_and_box():
    cov = np.array([[1e-4, 2.4e-4], [2.4e-4, 9e-4]])  # correlation 0.8
    dist = parameter_distribution(_result(cov))
    assert dist.source == "covariance" and dist.names == ("theta1", "theta2")
    n = 20000
    s = draw_samples(n, 3, dist, {"k2": [1.0, 3.0], "k1": [1.5, 2.5]})
    X = np.column_stack([s.params["theta1"], s.params["theta2"]])
    # mean within 4 standard errors, covariance entries within 5 %
    se = np.sqrt(np.diag(cov) / n)
    assert np.all(np.abs(X.mean(axis=0) - dist.mean) < 4 * se)
    np.testing.assert_allclose(np.cov(X.T), cov, rtol=0.05)
    assert np.all(s.params["d_amp"] == 0.2)  # fixed parameters are held
    for k, (lo, hi) in {"k1": (1.5, 2.5), "k2": (1.0, 3.0)}.items():
        g = s.gains[k]
        assert g.min() >= lo and g.max() <= hi
        assert abs(g.mean() - (lo + hi) / 2) < 4 * (hi - lo) / np.sqrt(12 * n)
        assert abs(g.var() - (hi - lo) ** 2 / 12) < 0.05 * (hi - lo) ** 2 / 12
    # same seed -> same samples; another seed -> others
    s2 = draw_samples(n, 3, dist, {"k1": [1.5, 2.5], "k2": [1.0, 3.0]})
    assert np.array_equal(s2.params["theta1"], s.params["theta1"]) and np.array_equal(s2.gains["k1"], s.gains["k1"])
    assert not np.array_equal(draw_samples(n, 4, dist).params["theta1"], s.params["theta1"])


def test_std_fallback_and_truncation():
    dist = parameter_distribution(_result(), bounds={"theta2": (0.17, 0.23)})
    assert dist.source == "std"
    np.testing.assert_allclose(dist.cov, np.diag([1e-4, 9e-4]))
    s = draw_samples(5000, 1, dist)
    assert s.params["theta2"].min() >= 0.17 and s.params["theta2"].max() <= 0.23
    assert s.rejected > 0
    assert abs(np.corrcoef(s.params["theta1"], s.params["theta2"])[0, 1]) < 0.06


def test_bad_inputs():
    with pytest.raises(DataError, match="d_amp"):
        parameter_distribution(_result(), names=["d_amp"])
    bad = np.array([[1e-4, 1e-3], [1e-3, 1e-4]])  # indefinite
    with pytest.raises(DataError, match="positive semi-definite"):
        parameter_distribution(_result(bad))
    with pytest.raises(DesignError):
        draw_samples(0, 1)
    with pytest.raises(DesignError, match="k1"):
        draw_samples(3, 1, gain_box={"k1": [2.0, 1.0]})
    with pytest.raises(DesignError, match="horizon"):
        RunSpec.from_file(SUN, t_final=0.0105).build()


def test_split_and_progress():
    s = Samples(10, {"a": np.arange(10.0)}, {})
    assert split_samples(s, 4) == [(0, 4), (4, 8), (8, 10)]
    buf = io.StringIO()
    bar = ProgressBar(10, "x", stream=buf)
    for _ in range(10):
        bar.update(1)
    lines = buf.getvalue().splitlines()
    assert lines[-1].startswith("x [") and "10/10" in lines[-1]


def test_summary_fractions_against_direct_count():
    rng = np.random.default_rng(0)
    n = 200
    x2 = rng.uniform(1.0, 2.0, n)
    emax = rng.uniform(0.0, 0.2, n)
    fin = rng.uniform(size=n) > 0.1
    m = {"finite": fin, "limits": {"x2": 1.5}, "constraint_max": {"x2": x2},
         "tracking_max_after_transient": {"e": emax}, "tracking_rmse": {"e": emax / 2}}
    s = summarize(m, tracking_bounds={"e": 0.1}, rmse_bounds={"e": 0.03})
    met_c = sum(1 for i in range(n) if fin[i] and x2[i] <= 1.5) / n
    met_t = sum(1 for i in range(n) if fin[i] and emax[i] <= 0.1) / n
    met_r = sum(1 for i in range(n) if fin[i] and emax[i] / 2 <= 0.03) / n
    assert s["constraints"]["x2"]["fraction_met"] == pytest.approx(met_c, abs=0)
    assert s["tracking"]["e"]["fraction_met"] == pytest.approx(met_t, abs=0)
    assert s["rmse"]["e"]["fraction_met"] == pytest.approx(met_r, abs=0)
    assert s["finite"] == pytest.approx(np.mean(fin))
    with pytest.raises(DesignError, match="tracking_bounds.z"):
        summarize(m, tracking_bounds={"z": 1.0})


@pytest.fixture(scope="module")
def sun_study():
    spec = RunSpec.from_file(SUN, t_final=1.5)
    dist = parameter_distribution(_result(np.array([[1e-4, 0.0], [0.0, 9e-4]])))
    samples = draw_samples(24, 11, dist, {"k1": [1.5, 2.5], "k2": [1.5, 2.5]})
    return spec, samples, run_local(spec, samples, progress=False)


def test_local_matches_single_runs(sun_study):
    """Mapped samples agree with one-at-a-time runs, and the fractions with a direct count."""
    from dataclasses import replace

    from idkit.simulation.runner import simulate_run

    spec, samples, local = sun_study
    run = spec.build()
    for i in (0, 13):
        r = replace(run, params={**run.params, **{k: float(v[i]) for k, v in samples.params.items()}},
                    gains={**run.gains, **{k: float(v[i]) for k, v in samples.gains.items()}})
        m = simulate_run(r).metrics
        assert local.metrics["tracking_rmse"]["e"][i] == pytest.approx(m["tracking_rmse"]["e"], rel=1e-10)
        for c in m["constraints"]:
            assert local.metrics["constraint_max"][c["name"]][i] == pytest.approx(c["max"], rel=1e-10)
    s = summarize(local)
    for name, lim in local.metrics["limits"].items():
        direct = np.mean(local.metrics["constraint_max"][name] <= lim)
        assert s["constraints"][name]["fraction_met"] == pytest.approx(direct)


def test_dask_matches_local(sun_study):
    """The Dask path (LocalCluster, 2 processes, other chunking) returns exactly the local numbers."""
    pytest.importorskip("dask.distributed")
    spec, samples, local = sun_study
    buf = io.StringIO()
    dk = run_dask(spec, samples, n_workers=2, processes=True, chunk_size=5, stream=buf)
    assert dk.chunks == 5 and dk.backend.startswith("dask")
    assert "24/24" in buf.getvalue()
    for key in ("tracking_rmse", "tracking_max_after_transient", "control_energy", "state_max_abs",
                "constraint_max"):
        for name, v in local.metrics[key].items():
            np.testing.assert_array_equal(dk.metrics[key][name], v, err_msg=f"{key}.{name}")
    np.testing.assert_array_equal(dk.metrics["finite"], local.metrics["finite"])


def test_process_pool_matches_local(sun_study):
    """run_local with 2 spawned processes (chunks rebuilt per process) returns exactly the one-process numbers."""
    spec, samples, local = sun_study
    pp = run_local(spec, samples, processes=2, threads=1, chunk_size=7, progress=False)
    assert pp.backend.startswith("local (2 processes)")
    for name, v in local.metrics["tracking_rmse"].items():
        np.testing.assert_array_equal(pp.metrics["tracking_rmse"][name], v)
    for name, v in local.metrics["constraint_max"].items():
        np.testing.assert_array_equal(pp.metrics["constraint_max"][name], v)


def test_sampling_keeps_tiny_variances_beside_huge_ones():
    # variances 1e-22 and 1e13 in one covariance (as the EHS identification gives): the sample
    # standard deviations must match both
    from idkit.simulation.montecarlo import ParameterDistribution, draw_samples

    sd = np.array([1e-11, 2.4e-6, 3e6])
    R = np.array([[1.0, 0.3, -0.2], [0.3, 1.0, 0.1], [-0.2, 0.1, 1.0]])
    cov = R * np.outer(sd, sd)
    dist = ParameterDistribution(("a", "b", "c"), np.array([5.8e-7, 4.3e-4, 5.3e8]), cov, "covariance")
    s = draw_samples(4000, 3, dist)
    X = np.column_stack([s.params[n] for n in ("a", "b", "c")])
    assert np.allclose(X.std(axis=0) / sd, 1.0, atol=0.05)
    assert np.allclose(np.corrcoef(X.T), R, atol=0.05)
