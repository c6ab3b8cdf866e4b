"""Generate the design-study notebooks of ``notebooks/`` (without outputs) with nbformat.

Run from the repository root::

    .venv/bin/python scripts/make_notebooks.py

Each notebook uses only idkit's API (no dynamics are defined in a notebook), draws its own
figures from the returned data, and has a fast mode: ``IDKIT_FAST=1`` selects shorter horizons
and fewer samples (``tests/test_notebooks.py`` runs every notebook that way).
"""
from __future__ import annotations

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "notebooks"

SETUP = '''import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

FAST = os.environ.get("IDKIT_FAST", "0") == "1"   # IDKIT_FAST=1: short horizons, few samples
ROOT = Path.cwd().parent if Path.cwd().name == "notebooks" else Path.cwd()
DESIGN = ROOT / "design"
print("fast mode" if FAST else "full mode", "- repository", ROOT)'''

HELPERS = '''from idkit.certification.certify import certify
from idkit.scenario import load_design
from idkit.simulation.runner import simulate_run
from idkit.reporting.tables import conditions_table, metrics_table'''


def _nb(cells: list) -> nbformat.NotebookNode:
    nb = new_notebook(cells=cells)
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.metadata["language_info"] = {"name": "python"}
    return nb


def md(text: str) -> nbformat.NotebookNode:
    return new_markdown_cell(text.strip())


def code(text: str) -> nbformat.NotebookNode:
    return new_code_cell(text.strip())


def sun2018() -> nbformat.NotebookNode:
    return _nb([
        md("""
# Sun et al. 2018: adaptive fuzzy control of a strict-feedback time-delay system with full-state constraints

Paper 002 (Int. J. Fuzzy Syst. 2018), Section 4, example (34): barrier Lyapunov functions keep
|x1|, |x2| below k_c1 = k_c2 = 1.5 while y tracks 0.5 cos 2t, with state delays tau1 = 1 s,
tau2 = 2 s.  This notebook simulates the closed loop of `design/sun2018_blf.toml`, checks
Theorem 1's conditions with `idkit.certification.certify`, and runs a Monte Carlo over the plant parameters and
the gains.  Everything below is measured by idkit; the verdicts are not tuned."""),
        code(SETUP),
        code(HELPERS),
        code('''T = 6.0 if FAST else 20.0
mod, design = load_design(str(DESIGN / "sun2018_blf.toml"), [f"simulation.t_final={T}"])
run = mod.runs(design)[0]
res = simulate_run(run)
metrics_table({run.label: res})'''),
        code('''df = res.to_pandas()
fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
ax[0].plot(df.index, df["yr"], "k--", label="y_r")
ax[0].plot(df.index, df["x1"], label="x1")
ax[0].legend(); ax[0].set_ylabel("output")
for name, a in (("x1", ax[1]), ("x2", ax[1])):
    a.plot(df.index, df[name], label=name)
ax[1].axhline(1.5, color="C3", ls=":", label="k_c = 1.5"); ax[1].axhline(-1.5, color="C3", ls=":")
ax[1].legend(); ax[1].set_ylabel("states")
ax[2].plot(res.time, res.inputs[:, 0])
ax[2].set_ylabel(f"input {res.input_names[0]}"); ax[2].set_xlabel("t [s]")
for a in ax: a.grid(alpha=0.3)
plt.show()'''),
        md("""
## Theorem 1's conditions

`mod.certification(design)` builds the paper's conditions at the design point (x*_10 measured on
the design's own simulation); `certify` checks each one in floats and rigorously in ball
arithmetic, and searches a certified gain box when every condition holds."""),
        code('''problem = mod.certification(design)
cert = certify(problem)
print("verdict:", cert["verdict"])
for f in cert["findings"][:6]:
    print("-", f)
conditions_table(cert)'''),
        md("""
## Monte Carlo

Plant parameters theta1, theta2 normal with 10 % standard deviation (an assumption of this
notebook: the paper gives no identification) and gains k1, k2: from the certified box when there
is one, otherwise uniform in +/-25 % around the design (stated as uncertified)."""),
        code('''from idkit.simulation.montecarlo import ParameterDistribution, RunSpec, draw_samples, run_local, summarize

N = 16 if FAST else 300
box = cert["gain_set"].get("box") or {}
gain_box = {g: box[g] for g in ("k1", "k2") if g in box} or {"k1": (1.5, 2.5), "k2": (1.5, 2.5)}
print("gain box:", gain_box, "(certified)" if box else "(NOT certified: the conditions do not hold)")
dist = ParameterDistribution(("theta1", "theta2"), np.array([0.1, 0.2]), np.diag([0.01**2, 0.02**2]), "std")
samples = draw_samples(N, 2018, dist, gain_box)
mc = run_local(RunSpec.from_file(str(DESIGN / "sun2018_blf.toml"), [f"simulation.t_final={T}"]), samples)
summary = summarize(mc, tracking_bounds={"e": 0.5})
pd.DataFrame({k: {"limit": v["limit"], "fraction met": v["fraction_met"], "worst": v["worst"]}
              for k, v in summary["constraints"].items()}).T'''),
        code('''fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
ax[0].hist(mc.metrics["constraint_max"]["x2"], bins=20); ax[0].axvline(1.5, color="C3", ls="--")
ax[0].set_xlabel("max |x2|"); ax[0].set_ylabel("samples")
ax[1].scatter(samples.gains["k1"], samples.gains["k2"], c=mc.metrics["constraint_max"]["x2"] <= 1.5, cmap="coolwarm_r", s=12)
ax[1].set_xlabel("k1"); ax[1].set_ylabel("k2"); ax[1].set_title("blue: x2 constraint met")
plt.tight_layout(); plt.show()'''),
    ])


def do2020() -> nbformat.NotebookNode:
    return _nb([
        md("""
# Do et al. 2020: IT2 fuzzy-neural control of a seat suspension with an MR damper

Paper 001.  `design/do2020_seat_control1.toml` runs the proposed control 1, the compared control
and the passive seat on bump and step road profiles; `design/do2020_seat_control2.toml` control 2.
The certification checks the paper's Riccati-based conditions with exact certificates."""),
        code(SETUP),
        code(HELPERS),
        code('''T = 3.0 if FAST else 10.0
mod, design = load_design(str(DESIGN / "do2020_seat_control1.toml"), [f"simulation.t_final={T}"])
results = {r.label: simulate_run(r) for r in mod.runs(design)}
metrics_table(results)'''),
        code('''fig, axes = plt.subplots(1, 2, figsize=(10, 3.5), sharey=True)
for ax, road in zip(axes, ("bump", "step")):
    for label, res in results.items():
        if label.endswith(road):
            err = list(res.metrics["tracking_rmse"])[0]
            ax.plot(res.time, res.signals[err] if err in res.signals else res.states[:, 0], label=label)
    ax.set_title(f"{road} road"); ax.set_xlabel("t [s]"); ax.grid(alpha=0.3); ax.legend(fontsize=8)
axes[0].set_ylabel("seat displacement (tracking error)")
plt.tight_layout(); plt.show()'''),
        code('''for f in ("do2020_seat_control1.toml", "do2020_seat_control2.toml"):
    m, d = load_design(str(DESIGN / f), [f"simulation.t_final={T}"])
    cert = certify(m.certification(d), box=not FAST)
    print(f, "->", cert["verdict"])
    for r in cert["riccati"]:
        print("   riccati", r["equation"], "exists", r["solution_exists"], "P>0", r["positive_definite"],
              "stabilizing", r["stabilizing"])
    for x in cert["findings"][:4]:
        print("   -", x)
conditions_table(cert)'''),
    ])


def li2020() -> nbformat.NotebookNode:
    return _nb([
        md("""
# Li et al. 2020: piezoelectric actuator with Bouc-Wen hysteresis

Paper 000.  Two steps: identify the Bouc-Wen model from the bundled log
`data/piezo_multisine.csv` (`idkit.identification.estimator`, M fixed to 1 since only ratios to M are
identifiable), then simulate the state-feedback design `design/li2020_piezo_sf.toml` and check
its Remark 4/5 conditions."""),
        code(SETUP),
        code(HELPERS),
        code('''from idkit.identification.logs import read_log
from idkit.identification.estimator import identify, make_dataset
from idkit.models import get_model

model = get_model("piezo_boucwen", input="u")
log = read_log(str(ROOT / "data" / "piezo_multisine.csv"))
data = make_dataset(model, log)
result = identify(model, data, fixed={"M": 1.0}, max_iter=15 if FAST else 100)
doc = result.to_json()
pd.DataFrame({n: {"estimate": p["value"], "std": p["std"], "ci95": p["ci95"]} for n, p in doc["parameters"].items()
              if not p["fixed"]}).T'''),
        code('''print("fit:", doc["fit"], "\\nsolver:", doc["solver"]["status"], doc["solver"]["iterations"], "iterations")'''),
        code('''T = 4.0 if FAST else 20.0
mod, design = load_design(str(DESIGN / "li2020_piezo_sf.toml"), [f"simulation.t_final={T}"])
results = {r.label: simulate_run(r) for r in mod.runs(design)}
metrics_table(results)'''),
        code('''fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
for label, res in results.items():
    ax[1].plot(res.time, res.signals["e"], label=label)
first = next(iter(results.values()))
refs = [n for n, _ in next(iter(mod.runs(design))).controller.reference_names]
for r in refs:
    if r in first.signals:
        ax[0].plot(first.time, first.signals[r], "k--", label=r)
ax[0].plot(first.time, first.states[:, 0], label=first.state_names[0]); ax[0].legend()
ax[1].set_ylabel("tracking error e"); ax[1].legend(fontsize=8); ax[1].set_xlabel("t [s]")
for a in ax: a.grid(alpha=0.3)
plt.show()'''),
        code('''cert = certify(mod.certification(design), box=not FAST)
print("verdict:", cert["verdict"], "| gain box:", cert["gain_set"].get("box"))
conditions_table(cert)'''),
    ])


def teleop() -> nbformat.NotebookNode:
    return _nb([
        md("""
# Bilateral teleoperation with a barrier non-singular fast terminal sliding mode (BNFTSMC)

Paper 003.  `design/teleop_bnftsmc.toml` runs the proposed controller and the PD baseline on the
two-link master/slave pair with communication delays.  The closed loop is large, so the fast mode
simulates a short horizon in CasADi's virtual machine (no C compilation) and skips the
certificate's gain-box search."""),
        code(SETUP),
        code(HELPERS),
        code('''T = 0.3 if FAST else 20.0
mod, design = load_design(str(DESIGN / "teleop_bnftsmc.toml"), [f"simulation.t_final={T}"])
results = {r.label: simulate_run(r, compile=False if FAST else None) for r in mod.runs(design)}
metrics_table(results)'''),
        code('''fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
for label, res in results.items():
    errs = list(res.metrics["tracking_rmse"])
    for ax, e in zip(axes, errs[:2]):
        ax.plot(res.time, res.signals[e], label=f"{label} {e}")
for ax in axes:
    ax.legend(fontsize=8); ax.grid(alpha=0.3)
axes[-1].set_xlabel("t [s]")
plt.show()'''),
        code('''if hasattr(mod, "certification") and not FAST:
    cert = certify(mod.certification(design))
    print("verdict:", cert["verdict"])
    display(conditions_table(cert))
else:
    print("certificate skipped in fast mode (run `idkit certify design/teleop_bnftsmc.toml`)")'''),
    ])


def ehs() -> nbformat.NotebookNode:
    return _nb([
        md("""
# Pump-controlled electro-hydraulic system: identify -> certify -> simulate

Paper 004 (integrated model-based backstepping, IBS).  The flagship study
`design/pipeline_ehs.toml` (also `make demo`): the bundled log `data/ehs_random.csv` gives the
identified ranges of V10, V20, D1, beta_e; those ranges replace Table 3's in the conditions on k3
and l3, which gives a certified (k3, l3) box; the IBS closed loop then runs over the identified
uncertainty with gains drawn from the box.  `idkit.pipeline.run_pipeline` is the Python API of
`idkit run`."""),
        code(SETUP),
        code(HELPERS),
        code('''from idkit.pipeline import run_pipeline

out = ROOT / "out" / "notebooks" / "ehs_study"   # out/ is ignored by git; rerunning replaces the files
fast = ["montecarlo.t_final=0.5", "simulate.t_final=1.0", "identify.max_iter=20"] if FAST else []
study = run_pipeline(DESIGN / "pipeline_ehs.toml", out, samples=12 if FAST else None, overrides=fast,
                     log=print, force=True)
print("report:", study.report)'''),
        code('''ident = study.identification["parameters"]
pd.DataFrame({n: {"estimate": p["value"], "std": p["std"], "ci95 low": p["ci95"][0], "ci95 high": p["ci95"][1]}
              for n, p in ident.items() if not p["fixed"]}).T'''),
        code('''cert = study.certificate
print("verdict:", cert["verdict"], "| certified box:", cert["gain_set"].get("box"))
conditions_table(cert)'''),
        code('''s = study.montecarlo["summary"]
rows = {f"constraint {k}": v for k, v in s["constraints"].items()}
rows.update({f"|{k}| after transient": v for k, v in s["tracking"].items()})
print(study.montecarlo["n"], "samples,", study.montecarlo["backend"], f"{study.montecarlo['wall_s']:.1f} s; finite", s["finite"])
pd.DataFrame(rows).T'''),
        code('''from IPython.display import Image, display
for name in ("nominal_tracking.png", "mc_tracking.png", "mc_gains.png"):
    if (out / name).exists():
        display(Image(filename=str(out / name)))'''),
        md("""
## IBS against the baselines

The same design file also runs the tuned PID and the DBS baseline (without the pipeline)."""),
        code('''T = 2.0 if FAST else 10.0   # the design's transient window is 1 s
mod, design = load_design(str(DESIGN / "ehs_ibs_sine.toml"), [f"simulation.t_final={T}"])
results = {r.label: simulate_run(r) for r in mod.runs(design)}
fig, ax = plt.subplots(figsize=(8, 3.5))
for label, res in results.items():
    ax.plot(res.time, 1e3 * res.signals["e"], label=label)
ax.set_xlabel("t [s]"); ax.set_ylabel("e [mm]"); ax.legend(); ax.grid(alpha=0.3)
plt.show()
metrics_table(results)'''),
    ])


def overview() -> nbformat.NotebookNode:
    return _nb([
        md("""
# idkit overview: the five papers at a glance

For every design file of `design/`: the closed loops it defines (simulated over a short horizon
here), the tracking metrics, and the certification verdict of the paper's conditions at the
design point (no gain-box search in this overview).  The per-paper notebooks go further:
`sun2018_blf`, `do2020_seat`, `li2020_piezo`, `teleop`, `ehs_ibs` (the identify -> certify ->
simulate pipeline)."""),
        code(SETUP),
        code(HELPERS),
        code('''files = ["sun2018_blf.toml", "do2020_seat_control1.toml", "li2020_piezo_sf.toml", "ehs_ibs_sine.toml",
         "teleop_bnftsmc.toml"]
T = 0.3 if FAST else 5.0
rows = []
for f in files:
    mod, design = load_design(str(DESIGN / f), [f"simulation.t_final={T}"])
    heavy = f.startswith("teleop")
    for run in mod.runs(design)[:2]:
        res = simulate_run(run, compile=False if (FAST and heavy) else None)
        m = res.metrics
        rows.append({"design": f, "run": run.label, "plant": run.plant.name,
                     "rmse": "; ".join(f"{k} {v:.3g}" for k, v in m["tracking_rmse"].items()),
                     "violated": ", ".join(c["name"] for c in m["constraints"] if c["violated"]) or "none",
                     "wall s": round(m["wall_s"], 2)})
pd.DataFrame(rows)'''),
        code('''verdicts = []
for f in files:
    mod, design = load_design(str(DESIGN / f), [f"simulation.t_final={T}"])
    if not hasattr(mod, "certification") or (FAST and f.startswith("teleop")):
        verdicts.append({"design": f, "verdict": "skipped"})
        continue
    cert = certify(mod.certification(design), box=False)
    failing = [c["id"] for c in cert["conditions"] if c["holds"] is False]
    verdicts.append({"design": f, "verdict": cert["verdict"], "failing conditions": ", ".join(failing) or "none"})
pd.DataFrame(verdicts)'''),
        code('''fig, ax = plt.subplots(figsize=(6, 3))
df = pd.DataFrame(rows)
ax.barh(df["design"] + " / " + df["run"], df["wall s"])
ax.set_xlabel("simulation wall time [s]"); ax.grid(alpha=0.3)
plt.tight_layout(); plt.show()'''),
    ])


NOTEBOOKS = {"sun2018_blf": sun2018, "do2020_seat": do2020, "li2020_piezo": li2020, "teleop": teleop,
             "ehs_ibs": ehs, "overview": overview}


def main() -> None:
    OUT.mkdir(exist_ok=True)
    for name, make in NOTEBOOKS.items():
        nb = make()
        for i, cell in enumerate(nb.cells):  # stable ids: regenerating gives the same files
            cell.id = f"{name}-{i:02d}"
        nbformat.validate(nb)
        path = OUT / f"{name}.ipynb"
        nbformat.write(nb, str(path))
        print(f"wrote {path.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
