"""Issue 21, sections 3 and 4: Monte Carlo exit codes and plots; nothing lost, nothing silent.

Every case of the hostile review is kept here as a short test: inputs never deleted, staging
folders unique and crash-safe, one-line errors instead of tracebacks and hangs, usage errors on
one line, inputs that were accepted silently now refused or warned about.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from idkit.cli.main import main as idkit_main

ROOT = Path(__file__).resolve().parents[1]
SUN = ROOT / "design" / "sun2018_blf.toml"
LI_SF = ROOT / "design" / "li2020_piezo_sf.toml"
PY = sys.executable


def _err_lines(capsys) -> list[str]:
    return [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]


# ------------------------------------------------------------------------------ section 3: montecarlo
def test_montecarlo_exits_1_when_samples_violate_a_constraint_like_simulate(tmp_path, capsys):
    """sun2018 at its design point exceeds |x2| <= 1.5 near t = 1 s: simulate and montecarlo both exit 1."""
    rc_mc = idkit_main(["montecarlo", str(SUN), "--samples", "3", "--seed", "1", "--t-final", "2",
                        "--out", str(tmp_path / "mc"), "--no-progress", "--no-plots"])
    out = capsys.readouterr().out
    rc_sim = idkit_main(["simulate", str(SUN), "--set", "simulation.t_final=2", "--set", "simulation.transient=1",
                         "--out", str(tmp_path / "sim"), "--no-plots", "--fixed-step"])
    capsys.readouterr()
    assert rc_mc == 1 and rc_sim == 1
    assert "FAILED: 3 of 3 samples miss x2 <= 1.5" in out
    summ = json.loads((tmp_path / "mc" / "summary.json").read_text())
    assert summ["all_pass"] is False and summ["constraints"]["x2"]["fraction_met"] == 0.0
    # without --vary every sample is the design point: its max |x2| is the recorded trajectory's
    traj = pd.read_csv(tmp_path / "sim" / "trajectory.csv")
    samples = pd.read_csv(tmp_path / "mc" / "samples.csv")
    assert len(samples) == 3
    x2 = [c for c in samples.columns if "x2" in c and "max" in c][0]
    np.testing.assert_allclose(samples[x2], np.abs(traj["x2"]).max(), rtol=1e-6)


def test_montecarlo_without_vary_runs_every_sample(tmp_path, capsys):
    """No --vary, no --gains: 20 samples (chunks of 2) used to write 10 rows and crash in samples.csv."""
    rc = idkit_main(["montecarlo", str(LI_SF), "--samples", "20", "--seed", "1", "--t-final", "1",
                     "--out", str(tmp_path / "mc"), "--no-progress", "--no-plots"])
    capsys.readouterr()
    assert rc == 0
    df = pd.read_csv(tmp_path / "mc" / "samples.csv")
    assert len(df) == 20 and df.nunique().max() <= 20
    metric = [c for c in df.columns if c.startswith("rmse") or "rmse" in c][0]
    assert df[metric].nunique() == 1  # every sample is the design point


def test_montecarlo_help_example_runs_and_writes_the_plots(tmp_path, capsys, monkeypatch):
    """The example of `idkit montecarlo --help` (certify, then sample) runs as printed (fewer samples)."""
    with pytest.raises(SystemExit):
        idkit_main(["montecarlo", "--help"])
    text = capsys.readouterr().out.split("example:", 1)[1]
    commands = [c.split() for c in text.replace("\\\n", " ").strip().splitlines()]
    assert [c[1] for c in commands] == ["certify", "montecarlo"]
    (tmp_path / "design").mkdir()
    shutil.copy(LI_SF, tmp_path / "design" / LI_SF.name)
    monkeypatch.chdir(tmp_path)
    assert idkit_main(commands[0][1:]) == 0
    mc = commands[1][1:]
    mc[mc.index("--samples") + 1] = "16"
    assert idkit_main(mc + ["--no-progress", "--t-final", "5"]) == 0  # fewer samples, a shorter horizon
    out = capsys.readouterr().out
    assert "FAILED" not in out
    d = tmp_path / "out" / "mc"
    for name in ("summary.json", "samples.csv", "mc_tracking.png", "mc_constraints.png", "mc_gains.png",
                 "mc_envelope.png"):
        assert (d / name).stat().st_size > 0, name
    summ = json.loads((d / "summary.json").read_text())
    df = pd.read_csv(d / "samples.csv")
    u_max = [c for c in df.columns if "u" in c and "max" in c]
    assert summ["all_pass"] is True and summ["constraints"]["u"]["fraction_met"] == 1.0
    assert u_max and (df[u_max[0]] <= 3.0).all()
    assert not list(tmp_path.glob("out/.idkit-*"))  # no staging folder left


# ------------------------------------------------------------------------------ (d) usage errors
@pytest.mark.parametrize("argv", [["simulate"], ["montecarlo", str(SUN), "--samples", "2"],
                                  ["simulate", str(SUN), "--out", "x", "--bogus"],
                                  ["montecarlo", str(SUN), "--samples", "two", "--seed", "1", "--out", "x"],
                                  ["run"]])
def test_usage_errors_are_one_line(argv, capsys):
    rc = idkit_main(argv)
    lines = _err_lines(capsys)
    assert rc == 2 and len(lines) == 1, lines
    assert lines[0].startswith(f"idkit {argv[0]}: error: ") and "--help" in lines[0]


# ------------------------------------------------------------------------------ (b) tracebacks
@pytest.mark.parametrize("value", ["nan", "inf", "-1", "0"])
def test_montecarlo_t_final_not_a_positive_number(value, tmp_path, capsys):
    rc = idkit_main(["montecarlo", str(SUN), "--samples", "2", "--seed", "1", "--t-final", value,
                     "--out", str(tmp_path / "mc")])
    lines = _err_lines(capsys)
    assert rc == 2 and len(lines) == 1 and "--t-final" in lines[0]
    assert not (tmp_path / "mc").exists()


@pytest.mark.parametrize("command", ["montecarlo", "run"])
def test_scheduler_empty_string_is_refused(tmp_path, capsys, command):
    """`--scheduler ""` ran locally without a word."""
    argv = {"montecarlo": ["montecarlo", str(SUN), "--samples", "2", "--seed", "1"],
            "run": ["run", str(ROOT / "design" / "pipeline_ehs.toml")]}[command]
    rc = idkit_main(argv + ["--scheduler", "", "--out", str(tmp_path / "o")])
    lines = _err_lines(capsys)
    assert rc == 2 and len(lines) == 1 and "--scheduler ''" in lines[0], lines
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------------------ (a) staging folders
_STAGE = r"""
import os, signal, sys, time
from pathlib import Path
import idkit.jsonio as j
out, mode = Path(sys.argv[1]), sys.argv[2]
real_replace, real_exchange = os.replace, j._exchange
def die():
    os.kill(os.getpid(), signal.SIGKILL)
if mode == "kill-after-exchange":
    j._exchange = lambda a, b: (real_exchange(a, b), die())
elif mode == "kill-before-exchange":
    j._exchange = lambda a, b: die()
elif mode == "kill-between-renames":  # a file system without renameat2's exchange
    j._exchange = lambda a, b: False
    def replace(src, dst):
        real_replace(src, dst)
        if Path(src).name == out.name:
            die()
    os.replace = replace
with j.staged_directory(out, ".idkit-run-", force=True) as tmp:
    (tmp / "new.txt").write_text("new")
    if mode == "hold":
        Path(sys.argv[3]).write_text("staging")
        time.sleep(60)
    if mode == "kill-while-staging":
        die()
"""


def _stage(out: Path, mode: str, *extra: str, wait: bool = True) -> subprocess.Popen:
    p = subprocess.Popen([PY, "-c", _STAGE, str(out), mode, *extra], stderr=subprocess.PIPE, text=True)
    if wait:
        p.communicate(timeout=60)
    return p


def _study(path: Path) -> None:
    path.mkdir()
    (path / "old.txt").write_text("previous study")


@pytest.mark.parametrize("mode, holds", [("kill-before-exchange", "old.txt"), ("kill-after-exchange", "new.txt"),
                                         ("kill-between-renames", None), ("kill-while-staging", "old.txt")])
def test_force_swap_survives_sigkill(tmp_path, mode, holds):
    """SIGKILL at any point of --force: out holds the old or the new folder, or the next run puts the old back."""
    from idkit.jsonio import check_output_dir

    out = tmp_path / "study"
    _study(out)
    p = _stage(out, mode)
    assert p.returncode == -9
    if holds is not None:
        assert sorted(x.name for x in out.iterdir()) == [holds]
    else:
        assert not out.exists()  # killed between the two renames: the previous study is aside...
    with pytest.raises(Exception, match="not empty"):
        check_output_dir(out)  # ... and the next command's first check renames it back
    assert sorted(x.name for x in out.iterdir()) == [holds or "old.txt"]
    assert sorted(x.name for x in tmp_path.iterdir()) == ["study"]  # the dead run's staging and lock removed


def test_live_staging_folder_of_another_output_is_never_removed(tmp_path):
    """`--out study` must not remove the live staging folder of `--out study.20261222` (PID parsed from the name)."""
    from idkit.jsonio import staged_directory

    flag = tmp_path / "flag"
    holder = _stage(tmp_path / "study.20261222", "hold", str(flag), wait=False)
    try:
        t0 = time.time()
        while not flag.exists() and time.time() - t0 < 60:
            time.sleep(0.05)
        live = [x for x in tmp_path.iterdir() if x.name.startswith(".idkit-run-study.20261222.")]
        assert len(live) == 2  # the folder and its lock
        for name in ("study", "study.20261222"):  # neither another output's nor the same output's live run
            with staged_directory(tmp_path / name, ".idkit-run-", force=True) as tmp:
                (tmp / "x").write_text("1")
        assert all(x.exists() for x in live)
    finally:
        holder.kill()
        holder.communicate(timeout=30)


def test_two_staging_folders_of_one_process_have_distinct_names(tmp_path):
    from idkit.jsonio import staged_directory

    with staged_directory(tmp_path / "a", ".idkit-run-") as t1, staged_directory(tmp_path / "a2", ".idkit-run-") as t2:
        assert t1 != t2 and t1.parent == t2.parent
        (t1 / "f").write_text("1")
        (t2 / "f").write_text("2")
    assert (tmp_path / "a" / "f").read_text() == "1" and (tmp_path / "a2" / "f").read_text() == "2"


# ------------------------------------------------------------------------------ (a) inputs never deleted
MOTOR = ROOT / "examples" / "dc_motor"


def _motor_setup(tmp_path: Path) -> tuple[Path, Path, Path]:
    """plants/ holds the plant file (and a study file); designs/ a design and a pipeline naming it."""
    plants, designs = tmp_path / "plants", tmp_path / "designs"
    plants.mkdir()
    designs.mkdir()
    shutil.copy(MOTOR / "dc_motor.py", plants / "dc_motor.py")
    (plants / "notes.txt").write_text("keep")
    text = (MOTOR / "motor_lqr.toml").read_text().replace('"dc_motor.py"', '"../plants/dc_motor.py"')
    (designs / "motor.toml").write_text(text.replace('params = "result.json"', ""))
    pipe = (MOTOR / "pipeline_motor.toml").read_text().replace('"dc_motor.py"', '"../plants/dc_motor.py"')
    pipe = pipe.replace('"../../data/dc_motor_id.csv"', f'"{ROOT / "data" / "dc_motor_id.csv"}"')
    (designs / "pipeline.toml").write_text(pipe.replace('"motor_lqr.toml"', '"motor.toml"'))
    return plants, designs / "motor.toml", designs / "pipeline.toml"


@pytest.mark.parametrize("command", ["simulate", "montecarlo", "run"])
def test_force_never_replaces_a_folder_holding_a_file_the_design_names(tmp_path, capsys, command):
    plants, design, pipeline = _motor_setup(tmp_path)
    argv = {"simulate": ["simulate", str(design)],
            "montecarlo": ["montecarlo", str(design), "--samples", "2", "--seed", "1"],
            "run": ["run", str(pipeline)]}[command]
    rc = idkit_main(argv + ["--out", str(plants), "--force"])
    lines = _err_lines(capsys)
    assert rc == 2 and len(lines) == 1 and "dc_motor.py" in lines[0] and "input" in lines[0], lines
    assert sorted(p.name for p in plants.iterdir()) == ["dc_motor.py", "notes.txt"]


def test_referenced_files_lists_every_file_a_design_names(tmp_path):
    from idkit.userfiles import referenced_files

    for name in ("plant.py", "result.json", "ref.csv"):
        (tmp_path / name).write_text("x")
    data = {"scenario": "generic", "plant": {"model": "plant.py:build", "params": "result.json"},
            "reference": {"kind": "csv", "file": str(tmp_path / "ref.csv")}, "controller": {"kind": "pid"},
            "list": ["plant.py", "missing.csv", 3.0]}
    got = referenced_files(data, tmp_path)
    assert sorted(Path(p).name for p in got) == ["plant.py", "ref.csv", "result.json"]


# ------------------------------------------------------------------------------ (b), (c) tracebacks and hangs
def _one_line_exit_2(argv: list[str], **kw) -> str:
    p = subprocess.run([PY, "-m", "idkit", *argv], stderr=subprocess.PIPE, text=True, timeout=60, **kw)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip() and not ln.startswith("idkit: loading user code")]
    assert p.returncode == 2 and len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    return lines[0]


def test_device_and_fifo_inputs_are_refused_in_one_line(tmp_path, capsys):
    """/dev/zero (ran out of memory) and a FIFO (blocked forever) as a log, a design file or a pipeline's data."""
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    _, _, pipeline = _motor_setup(tmp_path)
    pipe_zero = pipeline.with_name("zero.toml")
    pipe_zero.write_text(re.sub(r'data = "[^"]*"', 'data = "/dev/zero"', pipeline.read_text()))
    cases = [(["simulate", str(fifo), "--out", str(tmp_path / "o")], "is a named pipe (FIFO)"),
             (["montecarlo", str(fifo), "--samples", "2", "--seed", "1", "--out", str(tmp_path / "o")], "FIFO"),
             (["run", str(fifo), "--out", str(tmp_path / "o")], "FIFO"),
             (["run", str(pipe_zero), "--out", str(tmp_path / "o")], "/dev/zero: is a device")]
    for argv, phrase in cases:  # in-process: a hang would stop the test (the suite's own timeout), no traceback
        rc = idkit_main(argv)
        lines = [ln for ln in _err_lines(capsys) if not ln.startswith("idkit: loading user code")]
        assert rc == 2 and len(lines) == 1 and phrase in lines[0], (argv, lines)
    assert not (tmp_path / "o").exists()


def test_identify_refuses_a_device_or_fifo_log(tmp_path, capsys):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for data, phrase in (("/dev/zero", "/dev/zero: is a device"), (str(fifo), "is a named pipe (FIFO)")):
        rc = idkit_main(["identify", "--model", "piezo_boucwen", "--data", data])
        lines = _err_lines(capsys)
        assert rc == 2 and len(lines) == 1 and phrase in lines[0], lines


@pytest.mark.parametrize("argv", [["models"], ["linearize", "--model", "piezo_boucwen"]])
def test_stdout_on_a_full_device_is_one_line(argv):
    with open("/dev/full", "w") as full:
        line = _one_line_exit_2(argv, stdout=full)
    assert "No space left on device" in line


@pytest.mark.parametrize("command", ["simulate", "montecarlo"])
def test_full_disk_while_writing_keeps_the_previous_output(tmp_path, capsys, monkeypatch, command):
    import errno

    import idkit.simulation.montecarlo as mcmod
    import idkit.simulation.runner as runner

    out = tmp_path / "study"
    _study(out)

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(runner, "write_csv", full)  # every CSV table (trajectories, samples.csv)
    monkeypatch.setattr(mcmod, "write_csv", full, raising=False)
    argv = {"simulate": ["simulate", str(SUN), "--set", "simulation.t_final=0.05", "--set",
                         "simulation.transient=0.01", "--fixed-step"],
            "montecarlo": ["montecarlo", str(SUN), "--samples", "2", "--seed", "1", "--t-final", "0.05",
                           "--no-progress"]}[command]
    rc = idkit_main(argv + ["--out", str(out), "--force", "--no-plots"])
    lines = _err_lines(capsys)
    assert rc == 2 and len(lines) == 1 and "No space left on device" in lines[0] and "previous" in lines[0], lines
    assert sorted(x.name for x in out.iterdir()) == ["old.txt"]
    assert sorted(x.name for x in tmp_path.iterdir()) == ["study"]


# ------------------------------------------------------------------------------ (a) identify --plots
def test_identify_plots_never_overwrite_a_log(tmp_path):
    """`identify --plots DIR` with the --data log at DIR/compare_1.png overwrote the log."""
    from types import SimpleNamespace

    from idkit.errors import OutputError
    from idkit.identification.fitplots import plot_fit

    log = tmp_path / "compare_1.png"
    log.write_text("t,u,y\n0,0,0\n")
    other = SimpleNamespace(path=str(tmp_path / "elsewhere.csv"))
    with pytest.raises(OutputError, match="--plots.*is the input"):
        plot_fit(None, [other, SimpleNamespace(path=str(log))], None, tmp_path)
    assert log.read_text() == "t,u,y\n0,0,0\n" and sorted(p.name for p in tmp_path.iterdir()) == ["compare_1.png"]


def test_identify_plots_refused_before_the_fit_when_a_figure_would_replace_the_log(tmp_path, capsys):
    log = tmp_path / "compare_1.png"
    shutil.copy(ROOT / "data" / "piezo_multisine.csv", log)
    before = log.read_bytes()
    t0 = time.monotonic()
    rc = idkit_main(["identify", "--model", "piezo_boucwen", "--option", "input=u", "--data", str(log),
                     "--plots", str(tmp_path)])
    lines = _err_lines(capsys)
    assert rc == 2 and len(lines) == 1 and "--plots" in lines[0] and "is the input" in lines[0], lines
    assert time.monotonic() - t0 < 10 and log.read_bytes() == before  # no fit ran, the log is intact


_WRITER = r"""
import os, signal, sys, time
from pathlib import Path
from idkit.jsonio import replaced_atomically
with replaced_atomically(sys.argv[1], ".png") as tmp:
    tmp.write_bytes(b"half a png")
    if sys.argv[2] == "hold":
        Path(sys.argv[3]).write_text("writing")
        time.sleep(60)
    os.kill(os.getpid(), signal.SIGKILL)
"""


def test_temporary_files_of_killed_writers_are_removed_next_time(tmp_path):
    """kill -9 while a plot is written left plots/.compare_1.png.<random>.png behind for good."""
    from idkit.jsonio import replaced_atomically

    target = tmp_path / "compare_1.png"
    killed = subprocess.run([PY, "-c", _WRITER, str(target), "kill"], capture_output=True, text=True, timeout=60)
    assert killed.returncode == -9
    left = [p for p in tmp_path.iterdir() if p.name.startswith(".compare_1.png.")]
    assert len(left) == 1 and not target.exists()
    flag = tmp_path / "flag"
    live = subprocess.Popen([PY, "-c", _WRITER, str(target), "hold", str(flag)], stderr=subprocess.PIPE)
    try:
        t0 = time.time()
        while not flag.exists() and time.time() - t0 < 60:
            time.sleep(0.05)
        with replaced_atomically(target, ".png") as tmp:
            tmp.write_bytes(b"png")
        names = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".compare_1.png."))
        assert left[0].name not in names and len(names) == 1  # the dead writer's gone, the live one's kept
        assert target.read_bytes() == b"png"
    finally:
        live.kill()
        live.communicate(timeout=30)


# ------------------------------------------------------------------------------ (f) memory budget
_PEAK = r"""
import json, sys
from pathlib import Path
from idkit.cli.main import main
from idkit.scenario import load_design
from idkit.simulation.budget import estimate_refinement
design, out, sets = sys.argv[1], sys.argv[2], sys.argv[3:]
rc = main(["simulate", design, "--out", out] + [a for s in sets for a in ("--set", s)])
# VmHWM: this address space's peak (ru_maxrss would carry the forked test process's over the exec)
peak = 1024 * int(next(ln for ln in open("/proc/self/status") if ln.startswith("VmHWM:")).split()[1])
mod, d = load_design(design, sets)
runs = json.loads((Path(out) / "metrics.json").read_text())["runs"]
est = max(estimate_refinement(r, k).total for r in mod.runs(d)  # every halving the refinement ran
          for k in range(1, runs[r.label]["step_refinement"]["halvings"] + 1))
print(json.dumps({"rc": rc, "estimate": est, "peak": peak}))
"""


@pytest.mark.parametrize("design, sets", [
    (SUN, ["simulation.dt=0.01"]),  # a coarse step: the fixed part dominates (was 83 vs 93 MiB)
    pytest.param(SUN, ["simulation.t_final=60"], marks=pytest.mark.slow),  # the trajectory and histories dominate
])
def test_memory_estimate_bounds_the_measured_process_peak(tmp_path, design, sets):
    if not Path("/proc/self/status").exists():
        pytest.skip("no /proc (VmHWM)")
    p = subprocess.run([PY, "-c", _PEAK, str(design), str(tmp_path / "o"), *sets], capture_output=True, text=True,
                       timeout=300)
    doc = json.loads(p.stdout.strip().splitlines()[-1])
    assert doc["rc"] in (0, 1), p.stderr
    assert doc["peak"] <= doc["estimate"], doc  # the whole process (interpreter, CasADi, matplotlib) included


def test_monte_carlo_budget_counts_every_worker_process(tmp_path, capsys):
    from idkit.simulation.budget import estimate_run
    from idkit.simulation.montecarlo import RunSpec

    run = RunSpec.from_file(str(SUN), t_final=1.0).build()
    one, two = estimate_run(run, samples=10, record=False), estimate_run(run, samples=10, record=False, processes=2)
    assert two.total - one.total == two.workers >= 2 * 75 * 2**20  # each spawned worker measured at 75-110 MiB
    _, _, pipeline = _motor_setup(tmp_path)
    cores = len(os.sched_getaffinity(0))
    rc = idkit_main(["run", str(pipeline), "--out", str(tmp_path / "o"), "--set", f"montecarlo.processes={cores + 1}"])
    lines = _err_lines(capsys)
    assert rc == 2 and "montecarlo.processes" in lines[-1] and f"{cores} usable cores" in lines[-1]
    if cores >= 2:
        rc = idkit_main(["run", str(pipeline), "--out", str(tmp_path / "o"), "--set", "montecarlo.processes=2",
                         "--max-memory", "400M"])
        lines = _err_lines(capsys)
        assert rc == 4 and "2 processes" in lines[-1] and "over the memory budget" in lines[-1], lines
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------------------ (g) compile cache
_TWO = r"""
import json, sys
import casadi as ca
import numpy as np
from idkit.simulation.compile import compiled
x = ca.SX.sym("x", 2)
out = {}
for name, k in (("idk_two_a", 2.0), ("idk_two_b", 3.0)):  # two cached libraries with the same interface
    f, info = compiled(ca.Function(name, [x], [k * ca.sin(x)]))
    out[name] = {"value": np.array(f(np.array([0.3, -0.4]))).ravel().tolist(), "hit": info["cache_hit"],
                 "compiled": info["compiled"]}
print(json.dumps(out))
"""


def _two(cache: Path, wait: bool = True):
    from idkit.simulation.compile import compiler_available

    if compiler_available() is None:
        pytest.skip("no C compiler")
    p = subprocess.Popen([PY, "-c", _TWO], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "IDKIT_CACHE": str(cache)})
    if not wait:
        return p
    out, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    return json.loads(out), err


def test_swapped_cached_libraries_prove_their_key_at_load(tmp_path):
    """Two cached libraries swapped, their checksums recomputed: each must prove it is its own function."""
    import hashlib

    cache = tmp_path / "cache"
    first, err = _two(cache)
    assert "warning" not in err and all(v["compiled"] and not v["hit"] for v in first.values())
    ref = {"idk_two_a": 2 * np.sin([0.3, -0.4]), "idk_two_b": 3 * np.sin([0.3, -0.4])}
    for k, v in first.items():
        np.testing.assert_allclose(v["value"], ref[k], rtol=1e-14)
    libs = sorted(cache.glob("idk_two_*.so"))
    assert len(libs) == 2
    a, b = (x.read_bytes() for x in libs)
    for lib, data in zip(libs, (b, a)):  # swap the bytes, recompute the checksums beside them
        lib.write_bytes(data)
        lib.with_name(lib.name + ".sha256").write_text(f"{hashlib.sha256(data).hexdigest()}  {lib.name}\n")
    second, err = _two(cache)
    assert err.count("is not the function it is cached for") == 2, err
    for k, v in second.items():  # rebuilt at once: the right function, not the other one
        assert v["compiled"] and not v["hit"]
        np.testing.assert_allclose(v["value"], ref[k], rtol=1e-14)
    third, err = _two(cache)
    assert "warning" not in err and all(v["hit"] for v in third.values())


def test_concurrent_fills_of_a_fresh_cache_do_not_warn(tmp_path):
    """8 processes filling one fresh cache printed "cannot load cached library" (an entry removed while loaded)."""
    cache = tmp_path / "cache"
    procs = [_two(cache, wait=False) for _ in range(4)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), [e for _, e in outs]
    assert not [e for _, e in outs if "warning" in e], [e for _, e in outs]
    values = [{k: v["value"] for k, v in json.loads(o).items()} for o, _ in outs]
    assert all(v == values[0] for v in values)
    assert sum(not v["hit"] for o, _ in outs for v in json.loads(o).values()) == 2  # each compiled once, by one


# ------------------------------------------------------------------------------ (h) Dask clusters lost
def _dask_run(kill: str) -> tuple[Any, float]:
    """Run 12 one-sample chunks on a 2-worker in-process cluster; after the first chunk, lose the workers or
    the scheduler.  Returns the error and the seconds from the loss to it."""
    import threading

    distributed = pytest.importorskip("dask.distributed")
    from idkit.simulation.montecarlo import RunSpec, draw_varied, parse_vary, run_dask

    spec = RunSpec.from_file(str(SUN), t_final=2.0)
    smp, _ = draw_varied(12, 1, spec, [parse_vary("plant.theta1=uniform:0.05:0.15")])
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None)
    box: dict = {}
    started = threading.Event()

    class Stream:  # the progress bar's first line: a chunk is done, the rest are queued or running
        def write(self, text: str) -> int:
            started.set()
            return len(text)

        def flush(self) -> None:
            pass

    def go() -> None:
        try:
            box["result"] = run_dask(spec, smp, scheduler=cluster.scheduler_address, chunk_size=1, progress=True,
                                     stream=Stream(), compile=False, lost_timeout=1.0)
        except BaseException as exc:  # noqa: BLE001
            box["error"] = exc
        box["end"] = time.monotonic()

    th = threading.Thread(target=go, daemon=True)
    th.start()
    try:
        assert started.wait(60), box
        assert th.is_alive(), box
        lost = time.monotonic()
        cluster.scale({"workers": 0, "one": 1}[kill]) if kill != "scheduler" else cluster.close()
        th.join(60)
        assert not th.is_alive(), "run_dask still waiting a minute after the cluster was lost"
    finally:
        cluster.close()
    return box.get("error", box.get("result")), box["end"] - lost


@pytest.mark.parametrize("kill, phrase", [("workers", "has had no worker for 1 s"),
                                          ("scheduler", "Dask cluster at")])
def test_a_lost_dask_cluster_is_reported_within_the_timeout(kill, phrase):
    from idkit.errors import DesignError

    err, after = _dask_run(kill)
    assert isinstance(err, DesignError) and phrase in str(err) and "chunks not run" in str(err), err
    assert after < 15  # the stated timeout (1 s here, LOST_CLUSTER_TIMEOUT_S = 30 s by default) plus polling


def test_one_lost_dask_worker_is_recovered_with_the_local_numbers():
    from idkit.simulation.montecarlo import RunSpec, draw_varied, parse_vary, run_local

    res, _ = _dask_run("one")
    spec = RunSpec.from_file(str(SUN), t_final=2.0)
    smp, _ = draw_varied(12, 1, spec, [parse_vary("plant.theta1=uniform:0.05:0.15")])
    local = run_local(spec, smp, chunk_size=12, progress=False, compile=False)
    np.testing.assert_array_equal(res.metrics["tracking_rmse"]["e"], local.metrics["tracking_rmse"]["e"])


def test_a_scheduler_port_that_never_answers_is_refused_within_the_connect_timeout():
    import socket

    pytest.importorskip("dask.distributed")
    from idkit.errors import DesignError
    from idkit.simulation.montecarlo import RunSpec, draw_varied, run_dask

    spec = RunSpec.from_file(str(SUN), t_final=0.2)
    smp, _ = draw_varied(2, 1, spec, [])
    with socket.socket() as srv:  # accepts every connection, never says a word (hung past 90 s)
        srv.bind(("127.0.0.1", 0))
        srv.listen(16)
        t0 = time.monotonic()
        with pytest.raises(DesignError, match="accepted the connection but did not answer within 0.5 s"):
            run_dask(spec, smp, scheduler=f"tcp://127.0.0.1:{srv.getsockname()[1]}", progress=False,
                     connect_timeout=0.5)
        assert time.monotonic() - t0 < 10  # the connect timeout plus the 2 s grace of the deadline thread


# ------------------------------------------------------------------------------ (e) accepted silently
@pytest.mark.parametrize("offset, warned", [(1e12, True), (0.0, False), (1.7e9, False)])
def test_time_stamps_offset_by_1e12_s_warn_about_their_quantisation(tmp_path, capsys, offset, warned):
    from idkit.identification.logs import read_log

    t = np.arange(500) * 1e-3
    path = tmp_path / "log.csv"
    path.write_text("t,u,x\n" + "".join(f"{a + offset:.6f},{np.sin(a):.5f},{np.cos(a):.5f}\n" for a in t))
    log = read_log(path)
    err = capsys.readouterr().err
    spacing = float(np.spacing(offset + t[-1]))  # what a double holds near the stamps: 1.2e-4 s at 1e12 s
    assert (spacing > 1e-3 * 1e-3) == warned
    assert ("held to 0.00012 s by a float" in err) == warned and (err.count("\n") == 1) == warned
    assert np.max(np.abs(np.diff(log.time) - 1e-3)) <= spacing  # the times are the floats nearest the text


def test_a_plant_whose_nominal_lies_outside_its_bounds_is_refused_by_simulate(tmp_path, capsys):
    plants, design, _ = _motor_setup(tmp_path)
    text = (plants / "dc_motor.py").read_text()
    (plants / "dc_motor.py").write_text(text.replace('b.parameter("K", 0.1, lower=0.01', 'b.parameter("K", 5.0, lower=0.01'))
    rc = idkit_main(["simulate", str(design), "--out", str(tmp_path / "o")])
    lines = [ln for ln in _err_lines(capsys) if not ln.startswith("idkit: loading user code")]
    assert rc == 2 and len(lines) == 1 and "dc_motor.py:" in lines[0], lines
    assert "parameter K: nominal value 5 lies outside its own bounds [0.01, 1]" in lines[0]


# ------------------------------------------------------------------------------ (c) identify --substeps sized
@pytest.mark.parametrize("substeps, what", [(100000, "GiB"), (2000, r"2e\+07 RK4 steps")])
def test_identify_substeps_are_sized_before_the_integrator_is_built(substeps, what):
    """`identify --substeps 100000` hung (input stages of 45 GiB built before anything was checked)."""
    from idkit.errors import BudgetError
    from idkit.identification.openloop import MAX_OPENLOOP_STEPS, OpenLoop
    from idkit.models import get_model

    model = get_model("piezo_boucwen", input="u")
    t = np.arange(10000) * 1e-3
    t0 = time.monotonic()
    with pytest.raises(BudgetError, match=rf"--substeps {substeps}: simulating 10000 samples.*{what}"):
        OpenLoop(model, t, np.sin(t)[:, None], "foh", substeps)
    assert time.monotonic() - t0 < 5 and 9999 * substeps > MAX_OPENLOOP_STEPS
    ol = OpenLoop(model, t[:200], np.sin(t[:200])[:, None], "foh", 4)  # ordinary sizes are built as before
    assert ol.substeps == 4


@pytest.mark.parametrize("entry, phrase", [
    ({"D": {"value": 1e9, "std": 1e8, "ci95": [1e8, 1e10], "fixed": False}},
     "the range [1e+08, 1e+10] lies wholly outside the bounds [0.0001, 1000] that plant piezo_boucwen declares for D"),
    ({"bogus": {"value": 1.0, "std": 0.1, "ci95": [0.8, 1.2], "fixed": False}},
     "parameter 'bogus' is not a parameter of the plant piezo_boucwen"),
])
def test_a_hand_written_result_is_checked_against_the_plant(tmp_path, capsys, entry, phrase):
    """Hand-written --params (no model name) with D in [1e8, 1e10], or naming a parameter the plant lacks."""
    result = tmp_path / "hand.json"
    result.write_text(json.dumps({"parameters": entry}))
    rc = idkit_main(["certify", str(LI_SF), "--params", str(result)])
    lines = _err_lines(capsys)
    assert rc == 2 and len(lines) == 1 and phrase in lines[0], lines
