"""Generate ``notebooks/your_own_plant.ipynb`` (without outputs): the worked example of docs/your_own_plant.md.

Run from the repository root::

    .venv/bin/python scripts/make_user_plant_notebook.py

The notebook only calls idkit (the plant is the plant file ``examples/dc_motor/dc_motor.py``,
the log ``data/dc_motor_id.csv`` made by the independent scipy script) and writes its files to
``out/notebooks/`` (ignored by git).  Like the design studies of ``scripts/make_notebooks.py`` it is
executed here and stored with its outputs (its helpers ``execute``, ``cells_sha256`` and
``source_hash`` are reused); ``tests/test_user_plant_notebook.py`` checks the stored cells against
this script and, in the slow run, executes it again.
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

ROOT = Path(__file__).resolve().parents[1]
NAME = "your_own_plant"


def md(text: str) -> nbformat.NotebookNode:
    return new_markdown_cell(text.strip())


def code(text: str) -> nbformat.NotebookNode:
    return new_code_cell(text.strip())


CELLS = [
    md("""
# Your own plant: a DC motor with Coulomb friction, from a CSV log to certified, simulated gains

## Question

Can a control engineer take their own rig (here a brushed DC motor with Coulomb friction, not one
of the papers' plants) from a CSV log to identified parameters with intervals, a certified speed
controller and a closed-loop simulation over the identified uncertainty, without editing idkit?

## Set-up

The plant is a **plant file** (`examples/dc_motor/dc_motor.py`, a dozen lines with
`idkit.ModelBuilder`); the controller is declared in TOML (`scenario = "generic"`). Nothing in
idkit is edited. The log `data/dc_motor_id.csv` comes from `scripts/make_dc_motor_log.py`, a scipy
simulation that shares no code with idkit (true K = 0.12, J = 2e-3, b = 1e-3, Tc = 0.03).
The plant file runs as Python code; the design file and the log are data. See
`docs/your_own_plant.md` for the same steps on the command line."""),
    code('''import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import idkit

FAST = os.environ.get("IDKIT_FAST", "0") == "1"
ROOT = Path.cwd().parent if Path.cwd().name == "notebooks" else Path.cwd()
EX = ROOT / "examples" / "dc_motor"
OUT = ROOT / "out" / "notebooks"
OUT.mkdir(parents=True, exist_ok=True)
PLANT = str(EX / "dc_motor.py")
LOG_ID = os.path.relpath(ROOT / "data" / "dc_motor_id.csv")
LOG_VAL = os.path.relpath(ROOT / "data" / "dc_motor_val.csv")
print("fast mode" if FAST else "full mode", "- example in", os.path.relpath(EX))'''),
    md("""
## Results

### 1. Identify (R and L measured on the bench, held fixed)"""),
    code('''res = idkit.identify(PLANT, LOG_ID, fixed={"R": 2.0, "L": 0.05}, hold="zoh",
                     out=OUT / "dc_motor_result.json")
print(res.summary())
res.to_pandas()'''),
    code('''pred = idkit.predict(PLANT, res, LOG_VAL, hold="zoh")
print(pred.summary())   # on the validation log: RMSE at the noise level (0.01 A, 0.05 rad/s)
df = pred.to_pandas()
fig, ax = plt.subplots(2, 1, figsize=(8, 4.5), sharex=True)
for a, n in zip(ax, ("current", "speed")):
    a.plot(df.index, df[f"{n}_measured"], lw=0.6, label="measured")
    a.plot(df.index, df[f"{n}_predicted"], lw=0.9, label="predicted")
    a.set_ylabel(n); a.legend(fontsize=8)
ax[-1].set_xlabel("t [s]"); plt.tight_layout(); plt.show()'''),
    md("""
### 2. Certify the LQR and PID designs on the identified model

`certify` proves, in exact rational arithmetic, that the linearised closed loop is Hurwitz at the
operating point (and at the 16 corners of the 95 % intervals), and for LQR that its Riccati
equation has a stabilising solution P > 0. `verify` re-proves the certificate; because the design
names a plant file (Python), it is checked against our own design file and result (`design=`,
`params=`): a certificate alone never makes idkit run code it names."""),
    code('''params = OUT / "dc_motor_result.json"
for name in ("motor_lqr.toml", "motor_pid.toml"):
    cert = idkit.certify(EX / name, params=params, lmi=False)
    print(name, cert.verdict.upper(), "- re-verifies:", idkit.verify(cert, design=EX / name, params=params) == [])
    print("  ", cert.data["findings"][1])
cert.to_pandas().head()'''),
    md("""
### 3. Simulate on the nonlinear plant, at the identified values and at the interval corners"""),
    code('''sims = idkit.simulate(EX / "motor_lqr.toml", params=params, corners=not FAST)
fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
for run, sim in sims:
    d = sim.to_pandas()
    main = "_pcorner" not in run.label
    ax[0].plot(d.index, d["omega"], lw=1.6 if main else 0.6, color="C0" if main else "0.6")
    ax[1].plot(d.index, d["V"], lw=1.6 if main else 0.6, color="C1" if main else "0.6")
ax[0].plot(d.index, d["r"], "k--", lw=0.8, label="reference")
ax[0].set_ylabel("omega [rad/s]"); ax[0].legend()
ax[1].set_ylabel("V [V]"); ax[1].set_xlabel("t [s]")
plt.tight_layout(); plt.show()
print(len(sims), "runs; worst tracking error after the transient:",
      max(s.metrics["tracking_max_after_transient"]["e"] for _, s in sims))'''),
    md("""
### 4. Export the linearisation

`to_statespace` gives a python-control `StateSpace` (optional extra `control`);
`idkit linearize --model dc_motor.py --params result.json --at omega=30 --trim` writes the same
matrices as JSON."""),
    code('''model = idkit.get_model(PLANT).with_parameters(res.values)
try:
    import control
    x_op, u_op, _ = idkit.trim(model, model.parameters.nominal, {"omega": 30.0}, {})
    sys_ = model.to_statespace(x_op, u_op)
    print(sys_)
    print("poles:", control.poles(sys_))
except ImportError:
    print("python-control is not installed: pip install 'idkit[control]'")'''),
    md("""
## Interpretation

- The fit recovers the scipy script's true values inside their 95 % intervals, with residuals and
  validation errors at the log's noise levels (0.01 A, 0.05 rad/s): the model structure is right
  and the intervals are honest for this log (they are tight because the log is long and clean).
- Both designs are **certified** in exact arithmetic: the linearised closed loop is Hurwitz at the
  operating point and at the 16 corners of the identified box (a check at the corners, not a proof
  over the box), and the LQR Riccati solution is positive definite. This is local exponential
  stability of the nonlinear loop (Lyapunov's indirect method); nothing is claimed about large
  steps or saturation.
- The simulations on the nonlinear motor, at the identified values and at the corners, reach the
  new speed with no constraint violated; with intervals this tight the corner runs are almost on
  top of the nominal one.

## What to try next

- Your own log: replace `data/dc_motor_id.csv` (columns t, V, current, speed) and refit.
- A larger step (`reference.amplitude = 50`) drives the voltage into its 24 V limit: the
  anti-windup takes over, and the linear certificate no longer speaks for it; see the simulation.
- Your own controller and its conditions in a scenario file: `examples/dc_motor/pi_scenario.py`
  (docs/your_own_plant.md, section 8)."""),
]


def _helpers():
    spec = importlib.util.spec_from_file_location("make_notebooks", ROOT / "scripts" / "make_notebooks.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def build() -> nbformat.NotebookNode:
    """The notebook without outputs, with stable cell ids."""
    nb = new_notebook(cells=[nbformat.from_dict(c) for c in CELLS])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.metadata["language_info"] = {"name": "python"}
    for i, cell in enumerate(nb.cells):
        cell.id = f"{NAME}-{i:02d}"
    return nb


def main(execute: bool = True) -> None:
    """Build the notebook, execute it from ``notebooks/`` and write it with its outputs."""
    mk = _helpers()
    nb = build()
    nbformat.validate(nb)
    sources = {}
    if execute:
        for f in mk.execute(nb):
            p = Path(f).resolve()
            try:
                sources[p.relative_to(ROOT).as_posix()] = mk.source_hash(p)
            except ValueError:
                continue
    nb.metadata["idkit"] = {"generator": "scripts/make_user_plant_notebook.py", "cells_sha256": mk.cells_sha256(nb),
                            "sources": dict(sorted(sources.items()))}
    path = ROOT / "notebooks" / f"{NAME}.ipynb"
    tmp = path.with_suffix(".ipynb.part")
    nbformat.write(nb, str(tmp))
    tmp.replace(path)
    print(f"wrote {path.relative_to(ROOT)}" + (" with outputs" if execute else " without outputs"))


if __name__ == "__main__":
    main(execute="--no-execute" not in sys.argv[1:])
