"""Nothing half-done: atomic output folders, SIGTERM clean-up, a compile cache that cannot poison a run,
requests sized before they run, and logs read in bounded memory."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from idkit.errors import BudgetError, DataError, OutputError

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable


# ----------------------------------------------------------------------------------------- output folders
def test_staged_directory_replaces_whole_or_not_at_all(tmp_path):
    from idkit.jsonio import staged_directory

    out = tmp_path / "out"
    out.mkdir()
    (out / "trajectory_stale.csv").write_text("old\n")
    with pytest.raises(OutputError, match="not empty.*--force"):
        with staged_directory(out):
            pass
    with pytest.raises(RuntimeError):
        with staged_directory(out, force=True) as tmp:
            (tmp / "metrics.json").write_text("{}")
            raise RuntimeError("fails part-way")
    assert sorted(p.name for p in out.iterdir()) == ["trajectory_stale.csv"]  # the old folder, untouched
    with staged_directory(out, force=True) as tmp:
        (tmp / "metrics.json").write_text("{}")
        (tmp / "sub").mkdir()
        (tmp / "sub" / "a.csv").write_text("1\n")
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "sub"]  # no stale file merged in
    assert (out / "metrics.json").stat().st_mode & 0o777 == 0o666 & ~_umask()
    assert out.stat().st_mode & 0o777 == 0o777 & ~_umask()
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no staging or old folder left


def _umask() -> int:
    m = os.umask(0o022)
    os.umask(m)
    return m


def test_stale_staging_folders_of_killed_runs_are_removed(tmp_path):
    # a run killed with SIGKILL while staging leaves its folder and lock; the next run removes both, while a
    # folder named like an old-style staging folder of a dead PID is not removed on its name alone (issue 21:
    # owners are read from the lock, tests/test_nothing_lost.py)
    from idkit.jsonio import staged_directory

    code = ("import os, signal, sys; from idkit.jsonio import staged_directory\n"
            "with staged_directory(sys.argv[1], '.idkit-sim-') as t:\n"
            "    (t / 'metrics.json').write_text('{\"partial')\n    os.kill(os.getpid(), signal.SIGKILL)\n")
    killed = subprocess.run([PY, "-c", code, str(tmp_path / "out")], capture_output=True, text=True)
    assert killed.returncode == -9 and len(list(tmp_path.glob(".idkit-sim-out.*"))) == 2
    named = tmp_path / ".idkit-sim-out.99999999.abc"
    named.mkdir()
    with staged_directory(tmp_path / "out", ".idkit-sim-") as tmp:
        (tmp / "x").write_text("1")
    assert sorted(p.name for p in tmp_path.iterdir()) == [named.name, "out"] and (tmp_path / "out" / "x").exists()


def test_output_checks_before_work(tmp_path):
    from idkit.jsonio import check_output_dir, check_output_file

    f = tmp_path / "f.txt"
    f.write_text("x")
    for bad, phrase in (("", "empty"), (str(f), "existing file"), (str(f / "sub"), "is a file")):
        with pytest.raises(OutputError, match=phrase):
            check_output_dir(bad)
    for bad, phrase in (("", "empty"), (str(tmp_path), "directory"), (str(f / "x.json"), "is a file")):
        with pytest.raises(OutputError, match=phrase):
            check_output_file(bad)
    assert check_output_dir(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"  # parents made later
    assert not (tmp_path / "new").exists()


def test_simulate_refuses_a_non_empty_out_and_force_replaces_it(tmp_path):
    from idkit.cli.main import main

    out = tmp_path / "o"
    args = ["simulate", str(ROOT / "design/sun2018_blf.toml"), "--out", str(out), "--no-plots",
            "--set", "simulation.t_final=0.05", "--set", "simulation.transient=0.01"]
    assert main(args) == 0
    (out / "trajectory_stale.csv").write_text("from another run\n")
    assert main(args) == 2
    assert (out / "trajectory_stale.csv").exists()
    assert main(args + ["--force"]) == 0
    assert not (out / "trajectory_stale.csv").exists()
    metrics = json.loads((out / "metrics.json").read_text())
    assert {m["trajectory_file"] for m in metrics["runs"].values()} | {"trajectory.csv", "metrics.json"} == \
        {p.name for p in out.iterdir()}


# ----------------------------------------------------------------------------------------- SIGTERM
_STAGER = """
import os, signal, sys, time
from pathlib import Path
import idkit.cli.main as cli
from idkit.jsonio import staged_directory

def stage(argv):
    with staged_directory(argv[0], ".idkit-sim-") as tmp:
        (tmp / "metrics.json").write_text('{"half')
        Path(argv[1]).write_text("staging")
        time.sleep(30)
    return 0

sys.modules["fake_cmd"] = type(sys)("fake_cmd")
sys.modules["fake_cmd"].main = stage
cli.COMMANDS["stage"] = ("fake_cmd", "main", "test")
sys.exit(cli.main(["stage", sys.argv[1], sys.argv[2]]))
"""


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_sigterm_cleans_up_as_sigint(tmp_path, sig, code):
    out, flag = tmp_path / "out", tmp_path / "flag"
    p = subprocess.Popen([PY, "-c", _STAGER, str(out), str(flag)], stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while not flag.exists() and time.time() - t0 < 60:
        time.sleep(0.05)
    assert flag.exists()
    p.send_signal(sig)
    _, err = p.communicate(timeout=30)
    assert p.returncode == code, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert sorted(x.name for x in tmp_path.iterdir()) == ["flag"]  # no out, no .idkit-sim-* folder


@pytest.mark.slow
def test_monte_carlo_workers_end_with_their_parent(tmp_path):
    script = textwrap.dedent(f"""
        import sys
        import numpy as np
        from idkit.simulation.montecarlo import RunSpec, Samples, run_local
        import idkit.cli.main as cli
        def mc(argv):
            spec = RunSpec.from_file({str(ROOT / 'design/sun2018_blf.toml')!r}, ["simulation.t_final=20"])
            n = 6000
            s = Samples(n=n, params={{}}, gains={{"k1": np.linspace(1, 3, n)}}, rejected=0)
            run_local(spec, s, processes=2, chunk_size=2, progress=False)
            return 0
        sys.modules["mc_cmd"] = type(sys)("mc_cmd"); sys.modules["mc_cmd"].main = mc
        cli.COMMANDS["mc"] = ("mc_cmd", "main", "test")
        sys.exit(cli.main(["mc"]))
    """)
    p = subprocess.Popen([PY, "-c", script], stderr=subprocess.PIPE, text=True)
    workers: list[int] = []
    t0 = time.time()
    while time.time() - t0 < 60 and len(workers) < 2:
        time.sleep(0.5)
        out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(p.pid)], capture_output=True, text=True).stdout
        workers = [int(x) for x in out.split()]
    assert workers, "no worker processes started"
    time.sleep(2)
    t_kill = time.time()
    p.send_signal(signal.SIGTERM)
    p.communicate(timeout=120)
    assert p.returncode == 143
    assert time.time() - t_kill < 10, "the parent waited for its workers' queued chunks"
    time.sleep(1.5)
    alive = [w for w in workers if os.path.exists(f"/proc/{w}") and "zombie" not in
             Path(f"/proc/{w}/status").read_text().lower()]
    assert not alive, f"workers still running: {alive}"


# ----------------------------------------------------------------------------------------- compile cache
def _small_fn():
    import casadi as ca

    x = ca.SX.sym("x", 3)
    return ca.Function("idk_cache_probe", [x], [ca.sin(x) * ca.exp(x[0]) + ca.dot(x, x)])


@pytest.fixture
def cache(tmp_path, monkeypatch):
    from idkit.simulation.compile import compiler_available

    if compiler_available() is None:
        pytest.skip("no C compiler")
    d = tmp_path / "cache"
    d.mkdir()
    monkeypatch.setenv("IDKIT_CACHE", str(d))
    return d


def _eval(f):
    return np.array(f(np.array([0.1, -0.2, 0.3]))).ravel()


_PROBE = """
import json, sys
import casadi as ca
import numpy as np
from idkit.simulation.compile import compiled
x = ca.SX.sym("x", 3)
fn = ca.Function("idk_cache_probe", [x], [ca.sin(x) * ca.exp(x[0]) + ca.dot(x, x)])
f, info = compiled(fn)
v = np.array(f(np.array([0.1, -0.2, 0.3]))).ravel()
print(json.dumps({"info": info, "value": v.tolist()}))
"""


def _probe(cache: Path) -> tuple[dict, str]:
    p = subprocess.run([PY, "-c", _PROBE], capture_output=True, text=True, env={**os.environ, "IDKIT_CACHE": str(cache)},
                       timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]  # no SIGBUS, no traceback
    return json.loads(p.stdout), p.stderr


@pytest.mark.parametrize("damage", ["truncate", "garbage", pytest.param("group-writable", marks=pytest.mark.slow),
                                    pytest.param("no-checksum", marks=pytest.mark.slow)])
def test_cache_recovers_from_truncated_garbage_and_planted_libraries(cache, damage):
    """Each damage as a later process meets it: the library is checked, compiled again, and runs."""
    fn = _small_fn()
    ref = _eval(fn)  # CasADi's virtual machine in this process
    first, _ = _probe(cache)
    assert first["info"]["compiled"] and not first["info"]["cache_hit"]
    np.testing.assert_allclose(first["value"], ref, rtol=1e-14)
    (lib,) = list(cache.glob("*.so"))
    side = cache / (lib.name + ".sha256")
    assert side.exists()
    if damage == "truncate":
        lib.write_bytes(lib.read_bytes()[:1000])
    elif damage == "garbage":
        lib.write_bytes(os.urandom(lib.stat().st_size))
    elif damage == "group-writable":
        os.chmod(lib, 0o775)
    else:
        side.unlink()
    again, err = _probe(cache)
    assert again["info"]["compiled"] and not again["info"]["cache_hit"]  # compiled again, not loaded
    np.testing.assert_allclose(again["value"], ref, rtol=1e-14)
    if damage != "no-checksum":  # a library idkit never stored is replaced quietly
        assert "warning" in err and lib.name in err and len(err.strip().splitlines()) == 1, err
    third, err = _probe(cache)
    assert third["info"]["cache_hit"] and err == ""


def test_unsafe_cache_folder_falls_back_to_the_virtual_machine(cache, capfd):
    from idkit.simulation.compile import _warn, compiled

    _warn.cache_clear()
    os.chmod(cache, 0o777)
    fn = _small_fn()
    f, info = compiled(fn)
    assert not info["compiled"] and f is fn
    err = capfd.readouterr().err
    assert "writable by group or others" in err and "virtual machine" in err
    assert list(cache.iterdir()) == []


# ----------------------------------------------------------------------------------------- sizing
def test_memory_estimate_bounds_the_measured_peak_and_refuses_huge_runs(tmp_path):
    from idkit.scenario import load_design
    from idkit.simulation.budget import check_budget, estimate_run, parse_size
    from idkit.simulation.runner import simulate_run

    mod, d = load_design(str(ROOT / "design/sun2018_blf.toml"), ["simulation.t_final=40", "simulation.transient=1"])
    run = mod.runs(d)[0]
    simulate_run(run)  # compile outside the measurement
    tracemalloc.start()
    res = simulate_run(run)
    res.to_csv(tmp_path / "t.csv")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    est = estimate_run(run)
    assert peak <= est.total - est.fixed <= 4 * peak, (peak, est)
    long = mod.runs(load_design(str(ROOT / "design/sun2018_blf.toml"), ["simulation.t_final=1e5"])[1])[0]
    with pytest.raises(BudgetError, match=r"needs about [0-9.]+ GiB .*1e\+08 steps.*over the memory budget"):
        check_budget(estimate_run(long), parse_size("8G"))
    assert parse_size("1.5k") == 1536 and parse_size("2GiB") == 2 * 2**30 and parse_size("100") == 100


# ----------------------------------------------------------------------------------------- logs
def test_log_reading_memory_is_bounded_and_a_bom_is_accepted(tmp_path):
    from idkit.identification.logs import read_log

    n = 200_000
    rng = np.random.default_rng(0)
    t = np.arange(n) * 1e-3
    u, x = rng.standard_normal(n), rng.standard_normal(n)
    p = tmp_path / "big.csv"
    with open(p, "w", encoding="utf-8") as fh:
        fh.write("\ufefft,u,x\n")
        for a, b, c in zip(t, u, x):
            fh.write(f"{a:.3f},{b:.4f},{c:.4f}\n")
    size = p.stat().st_size
    import pandas  # noqa: F401  (the reader parses with pandas: its one-time import is not the log's memory)

    tracemalloc.start()
    log = read_log(p)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert log.n == n and log.time_column == "t"  # the BOM is not part of the first column's name
    ref = [float(f"{v:.4f}") for v in u]  # Python's own parsing of the same text
    assert np.array_equal(log.columns["u"], ref) and np.array_equal(log.time, [float(f"{v:.3f}") for v in t])
    assert peak <= 5 * size, (peak, size)
    with open(p, "a") as fh:
        fh.write(f"{n * 1e-3:.3f},0.1,1_0\n")
    with pytest.raises(DataError, match=rf"column 'x': data row {n + 1}.*not a number: '1_0'"):
        read_log(p)


def test_unwritable_parent_is_refused_before_work_and_outputs_are_0644(tmp_path, monkeypatch):
    """Root can write anywhere, so the unwritable parent is simulated by os.access; modes follow the umask."""
    from idkit.jsonio import check_output_dir, check_output_file, write_json_atomic

    real = os.access
    ro = tmp_path / "ro"
    ro.mkdir()
    monkeypatch.setattr(os, "access", lambda p, mode: False if Path(p) == ro else real(p, mode))
    with pytest.raises(OutputError, match="not writable"):
        check_output_file(ro / "cert.json")
    with pytest.raises(OutputError, match="not writable"):
        check_output_dir(ro / "missing" / "out")  # the nearest existing folder decides
    monkeypatch.setattr(os, "access", real)
    write_json_atomic(tmp_path / "r.json", {"a": 1})
    assert (tmp_path / "r.json").stat().st_mode & 0o777 == 0o666 & ~_umask()


def test_sigterm_during_compilation_leaves_no_compiler_temporaries(tmp_path):
    """A stand-in compiler ($CC) writes a temporary into $TMPDIR and hangs; SIGTERM must leave $TMPDIR empty."""
    fake = tmp_path / "fake-cc"
    fake.write_text("#!/bin/sh\necho partial > \"$TMPDIR/ccFAKE.s\"\ntouch \"$MARK\"\nsleep 60\n")
    fake.chmod(0o755)
    tmpdir, mark, out = tmp_path / "tmp", tmp_path / "started", tmp_path / "o"
    tmpdir.mkdir()
    env = {**os.environ, "CC": str(fake), "TMPDIR": str(tmpdir), "MARK": str(mark),
           "IDKIT_CACHE": str(tmp_path / "cache")}
    p = subprocess.Popen([PY, "-m", "idkit.cli.main", "simulate", str(ROOT / "design/sun2018_blf.toml"),
                          "--set", "simulation.t_final=0.01", "--set", "simulation.transient=0", "--no-plots",
                          "--out", str(out)], env=env, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while not mark.exists() and time.time() - t0 < 120 and p.poll() is None:
        time.sleep(0.05)
    assert mark.exists(), p.stderr.read() if p.poll() is not None else "the compiler was not called"
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 143, err
    assert list(tmpdir.iterdir()) == [] and not out.exists()
    assert not [f for f in (tmp_path / "cache").iterdir() if f.suffix in (".so", ".part")]


def test_design_ranges_at_their_boundaries():
    """Closed and open bounds, sibling bounds, the step rule and the global magnitude limit, at the edge."""
    from dataclasses import dataclass

    from idkit.design import MAX_STEPS, bounded, count, parse_design, positive, seed, step
    from idkit.errors import DesignError

    @dataclass(frozen=True)
    class S:
        t_final: float = positive(20.0, hi=1e9)
        dt: float = step(1e-3)
        transient: float = bounded(5.0, 0.0, "t_final")
        n: int = count(3, 1, 10)
        s: int = seed(0)
        c: tuple[float, ...] = bounded((0.0,), -1.0, 1.0, min_len=1, max_len=3)
        free: float = 1.0

    ok = [{"transient": 0.0}, {"transient": 20.0}, {"t_final": 1e9, "dt": 1.0}, {"n": 1}, {"n": 10},
          {"s": 2**63 - 1}, {"c": [-1.0, 1.0, 0.5]}, {"free": 1e15}, {"dt": 20.0}, {"dt": 20.0 / MAX_STEPS}]
    bad = [({"transient": -1e-12}, "transient"), ({"transient": 20.000001}, "transient"), ({"t_final": 0.0}, "t_final"),
           ({"dt": 0.0}, "dt"), ({"dt": 20.0 / MAX_STEPS / 1.01}, "dt"), ({"dt": 20.5}, "dt"), ({"n": 0}, "n"),
           ({"n": 11}, "n"), ({"s": -1}, "s"), ({"s": 2**63}, "s"), ({"c": []}, "c"), ({"c": [0, 0, 0, 0]}, "c"),
           ({"c": [1.5]}, "c"), ({"free": 1.0000001e15}, "free"), ({"free": 10**400}, "free"), ({"n": 2.0}, "n")]
    for d in ok:
        parse_design(d, S, file="f.toml", prefix="sim")
    for d, key in bad:
        with pytest.raises(DesignError, match=rf"key 'sim\.{key}'"):
            parse_design(d, S, file="f.toml", prefix="sim")


# ---------------------------------------------------------------- SIGTERM during the multi-start pool
@pytest.mark.parametrize("delay,cache", [(0.0, "cold"), (0.7, "cold"), (2.0, "cold"), (0.7, "as found")])
def test_sigterm_during_multistart_pool_exits_143_and_leaves_no_process(delay, cache, tmp_path_factory):
    """SIGTERM at a few offsets after the multi-start's workers appear: exit 143 within 10 s, no process left.

    The pool's wait is polled with a timeout and the signal is deferred, so it is never raised inside the
    pool's Condition.wait (which once left the parent and both workers asleep for good, issue 12).  With a cold
    compile cache the workers are compiling when the signal comes: the compiler (cc and its cc1, as, ld)
    must end with idkit too; with the cache as the environment has it (usually warm) they are fitting.
    """
    psutil = pytest.importorskip("psutil")
    env = dict(os.environ)
    if cache == "cold":
        env["IDKIT_CACHE"] = str(tmp_path_factory.mktemp("cold_cache"))
    cmd = [str(ROOT / ".venv/bin/idkit"), "identify", "--model", "ehs_pump", "--data",
           str(ROOT / "data/ehs_random.csv"), "--starts", "6", "--workers", "2"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    proc = psutil.Process(p.pid)
    kids: list = []
    t0 = time.time()
    while time.time() - t0 < 90 and p.poll() is None:
        kids = proc.children(recursive=True)
        if len(kids) >= 2:
            break
        time.sleep(0.02)
    if p.poll() is not None or len(kids) < 2:
        p.kill()
        pytest.fail(f"the multi-start pool did not start: {p.communicate()[1][-500:]}")
    time.sleep(delay)
    kids = proc.children(recursive=True) or kids
    t_kill = time.time()
    p.send_signal(signal.SIGTERM)
    try:
        _, err = p.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        for k in [proc, *proc.children(recursive=True)]:
            k.kill()
        pytest.fail("idkit identify still running 10 s after SIGTERM")
    assert p.returncode == 143, err
    assert time.time() - t_kill < 10
    assert "Traceback" not in err, err
    time.sleep(0.3)
    alive = [k.pid for k in kids if k.is_running() and k.status() != psutil.STATUS_ZOMBIE]
    assert not alive, f"pool workers left running: {alive}"


# ---------------------------------------------------------------- montecarlo --gains verifies the certificate
@pytest.mark.parametrize("rehash", [False, True])
def test_montecarlo_refuses_a_tampered_gain_box(tmp_path, capsys, rehash):
    """A certificate whose Kv box was widened to [-100, 100] is refused (exit 2) before any sample runs,
    by the check simulate --gains uses; the genuine certificate runs (only gains inside its box)."""
    from idkit.certification.certify import canonical_hash, certify
    from idkit.cli.main import main as idkit_main
    from idkit.scenario import load_design

    sf = str(ROOT / "design" / "li2020_piezo_sf.toml")
    mod, design = load_design(sf, [])
    cert = json.loads(json.dumps(certify(mod.certification(design), lmi=False)))
    good = tmp_path / "good.json"
    good.write_text(json.dumps(cert))
    cert["gain_set"]["box"]["Kv"] = [-100.0, 100.0]
    if rehash:  # a forger who also recomputes the content hash
        cert["integrity"] = {"sha256": canonical_hash(cert), "scope": "canonical JSON of every other field"}
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(cert))
    base = ["montecarlo", sf, "--seed", "1", "--samples", "3", "--no-progress", "--no-compile"]
    assert idkit_main(base + ["--gains", str(bad), "--out", str(tmp_path / "mc_bad")]) == 2
    err = capsys.readouterr().err
    assert "bad.json" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "mc_bad").exists()
    assert idkit_main(base + ["--gains", str(good), "--out", str(tmp_path / "mc_ok")]) == 0
    import csv

    with open(tmp_path / "mc_ok" / "samples.csv", newline="") as fh:
        kv = np.array([float(r["gain:Kv"]) for r in csv.DictReader(fh)])
    assert kv.size == 3
    lo, hi = json.loads(good.read_text())["gain_set"]["box"]["Kv"]
    assert np.all((kv >= lo) & (kv <= hi))


# ---------------------------------------------------------------- outputs never replace their inputs
def test_outputs_never_overwrite_or_delete_their_inputs(tmp_path, capsys):
    """identify --out LOG, certify --out DESIGN, simulate --out DIR-holding-the-design --force, a hard link
    to the log: each refused with exit 2 and a one-line message, every input (and an unrelated file) kept."""
    import shutil

    from idkit.cli.main import main as idkit_main

    log = tmp_path / "g.csv"
    shutil.copy(ROOT / "data" / "dc_motor_id.csv", log)
    d = tmp_path / "d"
    d.mkdir()
    design = d / "design.toml"
    shutil.copy(ROOT / "design" / "sun2018_blf.toml", design)
    (d / "notes.txt").write_text("unrelated")
    os.link(log, tmp_path / "hard.csv")
    before = {p: p.read_bytes() for p in (log, design, d / "notes.txt")}
    plant = str(ROOT / "examples" / "dc_motor" / "dc_motor.py")
    cases = [
        ["identify", "--model", plant, "--data", str(log), "--out", str(log)],
        ["identify", "--model", plant, "--data", str(log), "--out", str(tmp_path / "hard.csv")],
        ["certify", str(design), "--out", str(design)],
        ["simulate", str(design), "--out", str(d), "--force"],
        ["simulate", str(design), "--out", str(tmp_path), "--force"],
        ["montecarlo", str(design), "--seed", "1", "--samples", "2", "--out", str(d), "--force"],
    ]
    for argv in cases:
        assert idkit_main(argv) == 2, argv
        err = capsys.readouterr().err
        assert "input" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, (argv, err)
        assert {p: p.read_bytes() for p in before} == before, argv
        assert sorted(x.name for x in d.iterdir()) == ["design.toml", "notes.txt"], argv


def test_a_design_naming_a_python_file_says_it_runs_it(tmp_path):
    """A design with scenario = "evil.py" runs that file (it is code, as documented) and the command says so
    on stderr."""
    evil = tmp_path / "evil.py"
    evil.write_text(f"open({str(tmp_path / 'ran')!r}, 'w').write('x')\n")
    design = tmp_path / "d.toml"
    design.write_text('scenario = "evil.py"\n')
    p = subprocess.run([PY, "-m", "idkit", "simulate", str(design), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert (tmp_path / "ran").exists()  # documented: a design naming a .py scenario runs it
    assert f"idkit: loading user code from {evil}" in p.stderr, p.stderr
    assert p.returncode == 2 and "Traceback" not in p.stderr  # it is not a scenario: a one-line error


# ---------------------------------------------------------------- huge delays, a step that does not divide
@pytest.mark.parametrize("sets, key, words", [
    (["plant.tau1=1e9"], "plant.tau1", "history points"),                      # was OverflowError (int32)
    (["simulation.dt=0.0007", "simulation.t_final=0.3"], "simulation.dt", "not a multiple"),
])
def test_delay_and_step_errors_name_file_and_key(tmp_path, capsys, sets, key, words):
    from idkit.cli.main import main as idkit_main

    sun = str(ROOT / "design" / "sun2018_blf.toml")
    argv = ["simulate", sun, "--out", str(tmp_path / "o")] + [x for s in sets for x in ("--set", s)]
    assert idkit_main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    err = [ln for ln in err if not ln.startswith("idkit: note:")]
    assert len(err) == 1 and f"key '{key}'" in err[0] and words in err[0], err
    assert not (tmp_path / "o").exists()


def test_a_delay_counts_in_the_memory_estimate():
    """A 1e6 s delay at dt = 1 ms keeps 1e9 pre-history points (values and rates, 8 bytes each): the estimate
    counts them, so the budget refuses the run (exit 4) instead of allocating."""
    from idkit.simulation.budget import estimate_run
    from idkit.simulation.montecarlo import RunSpec

    sun = str(ROOT / "design" / "sun2018_blf.toml")
    small = estimate_run(RunSpec.from_file(sun).build())
    big = estimate_run(RunSpec.from_file(sun, ["plant.tau1=1e6"]).build())
    assert big.history - small.history == pytest.approx(2 * 8 * (1e6 - 1.0) / 1e-3, rel=1e-6)


# ---------------------------------------------------------------- output paths refused before any work
def test_unusable_output_paths_are_one_line_errors(tmp_path, capsys, monkeypatch):
    """/proc (no new entries even for root), a 300-character name, a symlink loop: exit 2, one line, no
    traceback, for a folder (simulate), a JSON file (certify) and a TSV (describe)."""
    from idkit.cli.main import main as idkit_main

    monkeypatch.chdir(tmp_path)
    os.symlink("loopB", "loopA")
    os.symlink("loopA", "loopB")
    sun = str(ROOT / "design" / "sun2018_blf.toml")
    long = "a" * 300
    cases = []
    for where, words in (("/proc/idkit_o", ("cannot create", "not writable")), (long, ("too long",)),
                         ("loopA/sub", ("loop",))):
        cases += [(["simulate", sun, "--out", where], words),
                  (["certify", sun, "--out", where + ".json"], words),
                  (["describe", "ehs_pump", "--tsv", where + ".tsv"], words)]
    for argv, words in cases:
        assert idkit_main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and any(w in err[0] for w in words), (argv, err)
    assert sorted(os.listdir(tmp_path)) == ["loopA", "loopB"]  # no probe or staging entry left


@pytest.mark.parametrize("damage", ["lib-is-a-folder", "checksum-is-a-folder", "garbage-with-its-checksum"])
def test_cache_entries_that_are_folders_or_garbage_with_a_matching_checksum(cache, damage):
    """A folder planted in place of a cached .so or its .sha256, or garbage whose checksum was recomputed:
    no IsADirectoryError / 'invalid ELF header' traceback; a one-line warning, and the right numbers."""
    import hashlib

    ref = _eval(_small_fn())
    first, _ = _probe(cache)
    (lib,) = list(cache.glob("*.so"))
    side = cache / (lib.name + ".sha256")
    if damage == "lib-is-a-folder":
        lib.unlink()
        lib.mkdir()
        (lib / "x").write_text("not empty")
    elif damage == "checksum-is-a-folder":
        side.unlink()
        side.mkdir()
        (side / "x").write_text("not empty")
    else:
        junk = os.urandom(lib.stat().st_size)
        lib.write_bytes(junk)
        side.write_text(f"{hashlib.sha256(junk).hexdigest()}  {lib.name}\n")
    again, err = _probe(cache)
    np.testing.assert_allclose(again["value"], ref, rtol=1e-14)
    assert "Traceback" not in err and "warning" in err and len(err.strip().splitlines()) == 1, err
    if damage == "garbage-with-its-checksum":  # it cannot prove its compiled-in key (issue 21): rebuilt at once
        assert "is not the function it is cached for" in err
        assert again["info"]["compiled"] and not again["info"]["cache_hit"]
        third, err = _probe(cache)
        assert third["info"]["compiled"] and third["info"]["cache_hit"] and "warning" not in err, err
        np.testing.assert_allclose(third["value"], ref, rtol=1e-14)


@pytest.mark.parametrize("where", ["a-file", "below-a-file", "/proc/idkit_cache"])
def test_unusable_cache_location_warns_and_runs_in_the_virtual_machine(tmp_path, monkeypatch, capfd, where):
    from idkit.simulation.compile import _warn, compiled, compiler_available

    if compiler_available() is None:
        pytest.skip("no C compiler")
    (tmp_path / "f").write_text("a file")
    path = {"a-file": tmp_path / "f", "below-a-file": tmp_path / "f" / "sub"}.get(where, where)
    monkeypatch.setenv("IDKIT_CACHE", str(path))
    _warn.cache_clear()
    fn = _small_fn()
    f, info = compiled(fn)
    assert not info["compiled"] and f is fn
    err = capfd.readouterr().err
    assert "cache folder" in err and "virtual machine" in err and len(err.strip().splitlines()) == 1, err


def test_a_huge_input_cell_prints_no_runtime_warnings(tmp_path):
    """One input cell of 1e300: the command ends with its one-line verdict/error and no numpy RuntimeWarning
    lines (the hold detection is scale-free, the substep check runs under np.errstate)."""
    import csv

    rows = list(csv.reader(open(ROOT / "data" / "dc_motor_id.csv", newline="")))
    rows[50][1] = "1e300"
    log = tmp_path / "big.csv"
    with open(log, "w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    p = subprocess.run([PY, "-m", "idkit", "identify", "--model", str(ROOT / "examples/dc_motor/dc_motor.py"),
                        "--data", str(log), "--starts", "1"], capture_output=True, text=True, timeout=300)
    assert p.returncode != 0 and "Warning" not in p.stderr and "Traceback" not in p.stderr, p.stderr[-1500:]
    assert p.stderr.strip().splitlines()[-1].startswith("idkit identify: error:"), p.stderr[-500:]


@pytest.mark.parametrize("argv, key, words", [
    (["linearize", "--model", "ehs_pump", "--at", "x1=1e308"], "--at", "not finite"),
    (["simulate", "design/sun2018_blf.toml", "--set", "gains.k1=1", "--set", " gains.k1 =5"], "gains.k1", "twice"),
    (["montecarlo", "design/sun2018_blf.toml", "--seed", "1", "--samples", "2", "--set", "gains.k1=1",
      "--set", "gains.k1=5"], "gains.k1", "twice"),
])
def test_non_finite_linearisation_and_repeated_set_are_refused(tmp_path, capsys, monkeypatch, argv, key, words):
    from idkit.cli.main import main as idkit_main

    monkeypatch.chdir(ROOT)
    out = ["--out", str(tmp_path / ("o.json" if argv[0] == "linearize" else "o"))]
    assert idkit_main(argv + out) == 2
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and f"key '{key}'" in err[0] and words in err[0], err
    assert "null" not in cap.out and not (tmp_path / "o").exists() and not (tmp_path / "o.json").exists()


# ---------------------------------------------------------------- result files: field types
@pytest.mark.parametrize("edit, column, words", [
    (lambda d: d["parameters"]["R"].__setitem__("fixed", "no"), "R.fixed", "true or false"),
    (lambda d: d["parameters"]["R"].__setitem__("std", "x"), "R.std", "non-negative number"),
    (lambda d: d["parameters"]["R"].__setitem__("std", -1.0), "R.std", "non-negative number"),
    (lambda d: d["parameters"]["R"].update(fixed=False, ci95=[3.0, 1.0]), "R", "interval"),
    (lambda d: d.__setitem__("x0", [0.0]), "x0", "entries"),
    (lambda d: d.__setitem__("x0", ["a", 0.0]), "x0", "finite numbers"),
])
def test_predict_checks_the_result_fields(tmp_path, capsys, edit, column, words):
    """A result written by hand (not by idkit) with a wrong type in one field: exit 2 naming the field."""
    from idkit.cli.main import main as idkit_main
    from idkit.models import get_model

    plant = str(ROOT / "examples" / "dc_motor" / "dc_motor.py")
    model = get_model(plant)
    doc = {"model": model.name,
           "parameters": {p.name: {"value": p.nominal, "std": None, "ci95": None, "fixed": True}
                          for p in model.parameters},
           "x0": [0.0] * len(model.state_names)}
    edit(doc)
    res = tmp_path / "r.json"
    res.write_text(json.dumps(doc))
    assert idkit_main(["predict", "--model", plant, "--params", str(res), "--data",
                       str(ROOT / "data" / "dc_motor_val.csv")]) == 2
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if not ln.startswith("idkit: loading")]
    assert len(err) == 1 and f"key '{column}'" in err[0] and words in err[0], err  # a JSON key, not a column


@pytest.mark.parametrize("key, value", [("gains.k1", -3), ("gains.k2", 0), ("gains.gamma", -1),
                                        ("bounds.eps1", -1), ("bounds.Theta", -0.5), ("fuzzy.width", 1e-300)])
def test_sun2018_values_outside_the_papers_domain_are_refused(tmp_path, capsys, key, value):
    """Sun et al. 2018 needs k_i > 0 and gamma > 0 (b of (33) positive) and eps_i >= 0; a basis width of
    1e-300 underflows: each refused before anything runs (exit 2 naming the key); the defaults still run."""
    from idkit.cli.main import main as idkit_main
    from idkit.errors import DesignError
    from idkit.scenario import load_design

    sun = str(ROOT / "design" / "sun2018_blf.toml")
    assert idkit_main(["simulate", sun, "--set", f"{key}={value}", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"key '{key}'" in err[0] and "outside" in err[0], err
    assert not (tmp_path / "o").exists()
    with pytest.raises(DesignError, match=key):
        load_design(sun, [f"{key}={value}"])
    load_design(sun, [])
