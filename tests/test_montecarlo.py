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


def test_montecarlo_command(tmp_path):
    """`idkit montecarlo`: samples.csv holds the seeded draws and each sample's metrics (checked against
    single runs in CasADi's virtual machine), summary.json the quantiles and pass rates of that table."""
    import csv
    import json
    from dataclasses import replace

    from idkit.cli.main import main
    from idkit.simulation.montecarlo import draw_varied, parse_vary
    from idkit.simulation.runner import simulate_run

    # (--gains needs a certificate that verifies for the design: tested in test_robustness.py on li2020)
    out = tmp_path / "mc"
    argv = ["montecarlo", SUN, "--samples", "12", "--seed", "5", "--vary", "plant.theta1=normal:0.1:0.02",
            "--vary", "gains.k1=uniform:1.5:2.5", "--t-final", "1.0", "--bound", "e=0.2",
            "--rmse-bound", "e=0.15", "--chunk", "5", "--no-progress", "--no-plots", "--out", str(out)]
    assert main(argv) == 1  # x2 exceeds its limit and the bounds are missed: exit 1, as idkit simulate (issue 21)
    rows = list(csv.DictReader(open(out / "samples.csv")))
    summ = json.loads((out / "summary.json").read_text())
    assert len(rows) == 12 and summ["samples"] == 12 and summ["chunks"] == 3 and summ["wall_s"] > 0
    assert summ["vary"]["plant.theta1"]["sets"] == "theta1" and summ["vary"]["gains.k1"]["sets"] == "k1"
    # the draws: the seed's generator, keys in sorted order, then the box
    spec = RunSpec.from_file(SUN, t_final=1.0)
    smp, _ = draw_varied(12, 5, spec, [parse_vary("gains.k1=uniform:1.5:2.5"),
                                       parse_vary("plant.theta1=normal:0.1:0.02")], {})
    rng = np.random.default_rng(5)
    k1 = rng.uniform(1.5, 2.5, 12)
    th1 = rng.normal(0.1, 0.02, 12)
    np.testing.assert_array_equal(smp.gains["k1"], k1)
    np.testing.assert_array_equal(smp.params["theta1"], th1)
    col = {k: np.array([float(r[k]) if r[k] != "" else np.nan for r in rows]) for k in rows[0]}
    np.testing.assert_allclose(col["gain:k1"], k1, rtol=1e-9)
    np.testing.assert_allclose(col["param:theta1"], th1, rtol=1e-9)
    # each sample's metrics against a single run at its values (virtual machine, no C)
    run = spec.build()
    for i in (0, 7):
        r = replace(run, params={**run.params, "theta1": float(th1[i])},
                    gains={**run.gains, "k1": float(k1[i])})
        m = simulate_run(r, compile=False).metrics
        assert col["rmse:e"][i] == pytest.approx(m["tracking_rmse"]["e"], rel=1e-8)
        assert col["max_after_transient:e"][i] == pytest.approx(m["tracking_max_after_transient"]["e"], rel=1e-8)
        cons = {c["name"]: c["max"] for c in m["constraints"]}
        assert col["constraint_max:x2"][i] == pytest.approx(cons["x2"], rel=1e-8)
    # summary: quantiles and pass rates of the table itself
    q = summ["quantiles"]["tracking_rmse"]["e"]
    for p in (0, 5, 50, 95, 100):
        assert q[f"q{p}"] == pytest.approx(np.percentile(col["rmse:e"], p), rel=1e-8)
    fin = col["finite"] == 1
    assert summ["tracking_bounds"]["e"]["fraction_met"] == pytest.approx(
        np.mean(fin & (col["max_after_transient:e"] <= 0.2)))
    assert summ["rmse_bounds"]["e"]["fraction_met"] == pytest.approx(np.mean(fin & (col["rmse:e"] <= 0.15)))
    assert summ["constraints"]["x2"]["fraction_met"] == pytest.approx(np.mean(fin & (col["constraint_max:x2"] <= 1.5)))


@pytest.mark.parametrize("vary,match", [
    ("plant.tau1=uniform:0.9:1.1", "structure"),
    ("initial.x1=normal:0.6:0.01", "initial state"),
    ("gains.k1=uniform:2:1", "LO < HI"),
    ("gains.k1=beta:1:2", "uniform:LO:HI"),
])
def test_montecarlo_command_refuses_bad_vary(tmp_path, capsys, vary, match):
    from idkit.cli.main import main

    out = tmp_path / "mc"
    rc = main(["montecarlo", SUN, "--samples", "3", "--seed", "1", "--vary", vary, "--t-final", "0.5",
               "--no-progress", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and match in err and len(err.strip().splitlines()) == 1
    assert err.count(vary.split("=")[0]) == 1, err  # the key is named once
    assert not out.exists()


def _start(cmd: list[str], log) -> "subprocess.Popen":
    import subprocess

    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


@pytest.mark.slow
def test_real_cluster_matches_local(sun_study, tmp_path):
    """A real multi-process Dask cluster (scheduler and 2 workers as subprocesses, 127.0.0.1 only)
    returns exactly the local numbers."""
    import json
    import shutil
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    pytest.importorskip("dask.distributed")
    dask_cli = Path(sys.executable).with_name("dask")
    if not dask_cli.exists():
        dask_cli = Path(shutil.which("dask") or "")
    if not dask_cli.is_file():
        pytest.skip("no dask command line")
    spec, samples, local = sun_study
    sched_file = tmp_path / "scheduler.json"
    log = open(tmp_path / "cluster.log", "w")
    procs = [_start([str(dask_cli), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                     "--scheduler-file", str(sched_file)], log)]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() or not sched_file.read_text().strip():
            assert procs[0].poll() is None, (tmp_path / "cluster.log").read_text()
            assert time.monotonic() < deadline, "scheduler did not start"
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for _ in range(2):
            procs.append(_start([str(dask_cli), "worker", address, "--nthreads", "1", "--nworkers", "1",
                                 "--host", "127.0.0.1", "--no-dashboard", "--death-timeout", "60"], log))
        from dask.distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=90)
            assert len(client.scheduler_info()["workers"]) == 2
            dk = run_dask(spec, samples, scheduler=client, chunk_size=5, progress=False)
        assert dk.chunks == 5
        for key in ("tracking_rmse", "tracking_max_after_transient", "control_energy", "state_max_abs",
                    "constraint_max"):
            for name, v in local.metrics[key].items():
                np.testing.assert_array_equal(dk.metrics[key][name], v, err_msg=f"{key}.{name}")
        np.testing.assert_array_equal(dk.metrics["finite"], local.metrics["finite"])
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)
        log.close()


@pytest.mark.parametrize("extra,rc,match", [
    (["--seed", "-1", "--samples", "3"], 2, "--seed must be an integer in [0, 2**63-1], got -1"),
    (["--seed", "1", "--samples", "1000000000000"], 4, "monte carlo of 1000000000000 samples of blf needs about"),
    (["--seed", "1", "--samples", "100000000"], 4, "over the memory budget"),
    (["--seed", "1", "--samples", "100000", "--max-memory", "20M"], 4, "over the memory budget of 20 MiB"),
])
def test_montecarlo_command_refuses_bad_seed_and_oversized_requests(tmp_path, capsys, extra, rc, match):
    # one line, the documented exit code (docs/exit_codes.md), nothing written, no sample drawn
    from idkit.cli.main import main

    out = tmp_path / "mc"
    got = main(["montecarlo", SUN, *extra, "--t-final", "0.5", "--no-progress", "--out", str(out)])
    err = capsys.readouterr().err
    assert got == rc and match in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_montecarlo_estimate_counts_the_samples_table():
    # the per-sample part grows linearly with the samples and covers at least the samples.csv cells
    from idkit.simulation.montecarlo import estimate_montecarlo

    run = RunSpec.from_file(SUN, t_final=0.5).build()
    a, b = estimate_montecarlo(run, 1000), estimate_montecarlo(run, 2000, extra_columns=3)
    cols = 2 + 2 * len(run.errors) + len(run.constraints) + len(run.plant.inputs) + len(run.plant.states)
    assert a.metrics >= 1000 * cols * (8 + 60) and b.metrics > 2 * a.metrics
    assert a.history == b.history  # one history set per thread, not per sample


def test_unreachable_scheduler_is_a_one_line_error(tmp_path, capsys):
    import socket
    import time

    pytest.importorskip("dask.distributed")
    from idkit.cli.main import main

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "mc"
    t0 = time.perf_counter()
    rc = main(["montecarlo", SUN, "--samples", "3", "--seed", "1", "--t-final", "0.2", "--no-progress",
               "--scheduler", f"tcp://127.0.0.1:{port}", "--out", str(out)])
    elapsed = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert rc == 2 and f"cannot reach scheduler tcp://127.0.0.1:{port}" in err, err
    assert len(err.strip().splitlines()) == 1 and not out.exists()
    assert elapsed < 25  # the short connection timeout, not dask's 30 s default and a traceback


def test_negative_seed_is_a_design_error():
    with pytest.raises(DesignError, match="seed"):
        draw_samples(3, -1)


def test_montecarlo_resolves_plant_paths_against_the_design_file(tmp_path, monkeypatch):
    """A generic design names its plant file relative to itself; run from another folder."""
    import shutil
    from pathlib import Path

    from idkit.cli.main import main as cli

    ex = tmp_path / "ex"
    shutil.copytree(Path(__file__).resolve().parents[1] / "examples" / "dc_motor", ex)
    design = ex / "motor_pid.toml"  # at the plant file's nominal values: no identification result here
    design.write_text("".join(line for line in design.read_text().splitlines(keepends=True)
                              if not line.startswith("params =")))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    rc = cli(["montecarlo", str(ex / "motor_pid.toml"), "--samples", "2", "--seed", "1",
              "--vary", "controller.kp=uniform:0.5:1", "--t-final", "0.2", "--out", str(tmp_path / "mc")])
    assert rc == 0
    assert (tmp_path / "mc" / "samples.csv").exists()
