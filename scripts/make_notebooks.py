"""Generate, execute and store the design-study notebooks of ``notebooks/`` (with their outputs).

Run from the repository root::

    .venv/bin/python scripts/make_notebooks.py            # every notebook (a few minutes on 2 cores)
    .venv/bin/python scripts/make_notebooks.py sun2018_blf

Each notebook is one design study: the question, the set-up, the results (inline plots and
tables, all drawn by idkit), the interpretation with the verdicts of ``docs/reproductions.md``
and their reasons, and what to try next.  The notebooks only call idkit: no function is defined
and no dynamics are written in a notebook.

Stored outputs are kept honest by a record in each notebook's metadata (``metadata.idkit``):

* ``cells_sha256``: hash of every cell's type and source, as this script builds them;
* ``sources``: for each idkit module the executed notebook had imported (read from the kernel's
  ``sys.modules`` after the last cell), a hash of its code (the AST without docstrings, so
  comment and docstring edits do not make outputs stale).

``tests/test_notebooks.py`` recomputes both: when a notebook's cells differ from this script or
any module it ran has changed since its outputs were made, the test fails and names the files;
rerun this script.  ``pytest -m slow tests/test_notebooks.py`` re-executes every notebook and
compares its text outputs with the stored ones, numbers rounded to 3 significant digits.
"""
from __future__ import annotations

import ast
import hashlib
import json
import sys
from pathlib import Path
from typing import Any, Callable

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "notebooks"

__all__ = ["NOTEBOOKS", "build", "cells_sha256", "source_hash", "execute", "main"]

SETUP = '''%matplotlib inline
from pathlib import Path

import pandas as pd
from IPython.display import Image, display

import idkit

ROOT = Path.cwd().parent if Path.cwd().name == "notebooks" else Path.cwd()
DESIGN = ROOT / "design"
OUT = ROOT / "out" / "notebooks"   # out/ is not tracked; rerunning replaces these files
pd.set_option("display.precision", 4)
print("idkit", idkit.__version__, "from", Path(idkit.__file__).parent.relative_to(ROOT))'''


def _nb(cells: list) -> nbformat.NotebookNode:
    nb = new_notebook(cells=cells)
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.metadata["language_info"] = {"name": "python"}
    return nb


def md(text: str) -> nbformat.NotebookNode:
    """A Markdown cell."""
    return new_markdown_cell(text.strip())


def code(text: str) -> nbformat.NotebookNode:
    """A code cell."""
    return new_code_cell(text.strip())


# ------------------------------------------------------------------------------------------ sun2018
def sun2018() -> nbformat.NotebookNode:
    """Paper 002: barrier Lyapunov functions for a strict-feedback system with state delays."""
    return _nb([
        md("""
# Sun et al. 2018: full-state constraints with barrier Lyapunov functions

## Question

Paper 002 (Int. J. Fuzzy Syst. 2018) claims that its adaptive fuzzy controller keeps
|x1| and |x2| below k_c1 = k_c2 = 1.5 at all times (Fig. 2, Theorem 1) while the output tracks
y_r = 0.5 cos 2t "primely" (Fig. 1), despite state delays of 1 s and 2 s.  Do the paper's own
example and gains (Section 4) deliver that, and do the gains meet the theorem's hypotheses?"""),
        md("""
## Set-up

* Design file `design/sun2018_blf.toml`: the Section 4 example (34), gains k1 = k2 = 2,
  kb1 = kb2 = 1, 20 s at 1 ms, constant history before t = 0.  The fuzzy basis is not given by
  the paper; the file's choice (Gaussian memberships) is written there.
* `idkit.simulate` runs the closed loop; `idkit.certify` checks Theorem 1's conditions in floating
  point and rigorously in ball arithmetic.
* The transient window (grey in the figures) is the first 5 s; "max after transient" figures
  are measured on [5, 20] s."""),
        code(SETUP),
        md("## Results\n\n### Closed loop at the paper's gains"),
        code('''sims = idkit.simulate(DESIGN / "sun2018_blf.toml")
(run, res), = sims
sims.metrics_table()'''),
        code('''for c in res.metrics["constraints"]:
    print(f"|{c['name']}| <= {c['limit']}: max {c['max']:.4g} -> {'VIOLATED' if c['violated'] else 'met'}")'''),
        code('''res.plot(["y", "yr", "e"], run=run)'''),
        md("""
The plant states with the constraint |x_i| <= 1.5 (red dotted), the times x2 is over it shaded
and overdrawn in red:"""),
        code('''res.plot(run=run)'''),
        md("### Theorem 1's conditions"),
        code('''cert = idkit.certify(DESIGN / "sun2018_blf.toml")
print("verdict:", cert.verdict)
for f in cert.data["findings"][:6]:
    print("-", f)
cert.conditions_table()'''),
        md("""
A slice of the condition set over (k1, k2) with gamma at the design value: the colours name the
conditions that fail in each region (floating point; the certificate above is the proof)."""),
        code('''problem = idkit.load_design(DESIGN / "sun2018_blf.toml").problem()
for f in idkit.plot_gain_slices(problem, cert.data["gain_set"].get("box"), OUT / "sun2018_slices",
                                n_grid=60, max_pairs=1):
    display(Image(filename=f))'''),
        md("""
### Would other gains keep the constraint?

A sweep (this notebook's choice, not the paper's): 200 gain pairs (k1, k2) drawn uniformly in
[0.5, 8]^2 (seed 2018), each closed loop run for the full 20 s; the requirement is the paper's
|x_i| <= 1.5 and, for tracking, max |e| <= 0.1 after the transient (20 % of the amplitude)."""),
        code('''mc = idkit.montecarlo(DESIGN / "sun2018_blf.toml", samples=200, seed=2018,
                      gains={"k1": (0.5, 8.0), "k2": (0.5, 8.0)}, tracking_bounds={"e": 0.1}, progress=False)
print(mc.summary(timing=False))  # the wall time varies from run to run
mc.plot()  # the paper's gains (k1 = k2 = 2) as a star'''),
        md("""
## Interpretation

Verdicts of [docs/reproductions.md](../docs/reproductions.md#002-sun-et-al-2018-strict-feedback-with-state-delays),
which the numbers above reproduce:

| claim | verdict | reason |
|---|---|---|
| Fig. 2: \\|x_i\\| <= 1.5 throughout | **not reproduced** | max \\|x2\\| = 1.833 > 1.5, first near t = 1 s (the red segments above) |
| Fig. 1: y tracks y_r "primely" | **not reproduced** | max \\|e\\| after 5 s is 0.367, 73 % of the 0.5 amplitude: the adaptive term stays small and the feedback leaves the delayed terms and y_r' uncompensated |
| Theorem 1: constraints never violated | hypothesis fails | k_b2 <= k_c2 - x*_10 needs x*_10 <= 0.5, the run measures x*_10 = max \\|alpha1\\| = 1.889, so the theorem's conclusion is not owed |
| (33): \\|z1\\| -> sqrt(2c/b), small | **vacuous** | sqrt(2c/b) >= 3.16 even with the most favourable unknowns, above k_b1 = 1 |

The violation is therefore not a simulation artefact: the simulator is checked against an
independent scipy method-of-steps solution (difference below 1e-6 over 20 s), and the certificate
shows that the paper's gains do not satisfy the theorem that would have excluded it.  The gain
sweep adds a design answer: no pair in [0.5, 8]^2 keeps |x2| <= 1.5 (0 % in the printout above),
so retuning k1, k2 alone does not rescue the constraint with this basis and reference."""),
        md("""
## What to try next

* `idkit certify design/sun2018_blf.toml --plots out/sun_slices`: every pair of (k1, k2, gamma).
* Raise kb2 / lower the reference amplitude until `k_b2 <= k_c2 - x*_10` holds
  (`idkit simulate design/sun2018_blf.toml --set ...`) and check whether the constraint then holds.
* Widen the sweep to kb1, kb2 and gamma (`idkit montecarlo design/sun2018_blf.toml --samples 300
  --seed 1 --vary gains.kb2=uniform:0.5:3 ...`): whether the barrier widths, rather than k1, k2,
  decide the constraint is untested here."""),
    ])


# ------------------------------------------------------------------------------------------ do2020
def do2020() -> nbformat.NotebookNode:
    """Paper 001: IT2 fuzzy-neural control of a seat suspension with an MR damper."""
    return _nb([
        md("""
# Do et al. 2020: seat suspension with an MR damper

## Question

Paper 001 (J. Franklin Inst. 2020) claims that its controls 1 and 2 suppress seat vibration
better than a compared control (Figs. 7, 9) with less energy (Figs. 8, 10), and that the
Riccati-like equations (20) and (41) give the positive definite P behind its stability proof at
the values of Table 1.  Are those equations solvable, and does the seat vibrate less?"""),
        md("""
## Set-up

* `design/do2020_seat_control1.toml`: control 1, the compared control and the passive seat, on a
  bump and a step road, 10 s each; `design/do2020_seat_control2.toml`: control 2.
* The runs use Q = +2I where Table 1 prints Q = -2I (for which the certificate below proves there
  is no solution); the 0.1 s input delay and Table 1's adaptation rates are kept.
* `idkit.certify` decides the Riccati equations exactly (Hamiltonian eigenvalues on the axis)."""),
        code(SETUP),
        md("## Results\n\n### Closed loops, control 1"),
        code('''runs1 = idkit.simulate(DESIGN / "do2020_seat_control1.toml")
runs1.metrics_table()'''),
        code('''bump = {r.label: s for r, s in runs1 if r.label.endswith("_bump")}
for label, s in bump.items():
    print(f"{label:>18}: seat RMS {s.metrics['tracking_rmse']['xs']:.4g} m")
runs1.select("_bump").plot(["xs", "vs"],
                           title="Bump road: seat displacement and velocity, control 1 against the compared control and passive")'''),
        md("### Control 2"),
        code('''runs2 = idkit.simulate(DESIGN / "do2020_seat_control2.toml")
runs2.metrics_table()'''),
        code('''runs2.select("_step").plot(["xs"],
                           title="Step road: seat displacement, control 2 against the compared control and passive")'''),
        md("### The Riccati-like equations (20) and (41)"),
        code('''for f in ("do2020_seat_control1.toml", "do2020_seat_control2.toml"):
    cert = idkit.certify(DESIGN / f, box=False)
    print(f, "->", cert.verdict)
    for r in cert.data["riccati"]:
        print("   ", r["equation"], "| solution exists:", r["solution_exists"], "| P > 0:", r["positive_definite"])
    for x in cert.data["findings"][:3]:
        print("   -", x)
cert.to_pandas()'''),
        md("""
## Interpretation

Verdicts of [docs/reproductions.md](../docs/reproductions.md) and
[reproductions/do2020.md](../docs/reproductions/do2020.md):

| claim | verdict | reason |
|---|---|---|
| (20)/(41) give P at Table 1 | **refuted** | with Q = -2I there is no real symmetric solution: the Hamiltonian has eigenvalues +-2.085j (20) and +-2.82j (41), proved exactly; scipy's CARE returned an indefinite P with residual 27 without an error up to scipy 1.16 (1.17.1 raises) |
| Figs. 7/9: better vibration suppression | **not reproduced** | every controlled run is 2-7x worse than the passive seat (compare the seat RMS above); the 0.1 s input delay together with Table 1's adaptation rates, above all gamma_D/beta = 1.2e4 in (24), destabilises the loop; with the adaptation frozen both controls beat passive |
| Figs. 8/10: lower control energy | **not reproduced** (control 1), partly (control 2) | the command energy of control 1 is orders of magnitude above the compared control's |"""),
        md("""
## What to try next

* Freeze the adaptation (`--set` the adaptation rates to 0) and compare with passive again.
* Remove the input delay and see whether Table 1's rates become stable.
* `idkit certify design/do2020_seat_control1.toml` prints the exact certificate of the
  Hamiltonian eigenvalues; `idkit verify` re-derives it from the file alone."""),
    ])


# ------------------------------------------------------------------------------------------ li2020
def li2020() -> nbformat.NotebookNode:
    """Paper 000: piezoelectric actuator with Bouc-Wen hysteresis."""
    return _nb([
        md("""
# Li et al. 2020: piezoelectric stage with Bouc-Wen hysteresis and input saturation

## Question

Paper 000 (IEEE Access 2020) claims that its state-feedback (SF) design tracks well and better
than its comparators (Figs. 1, 3) for gains satisfying Remark 4.  Two steps: can the Bouc-Wen
plant be identified from a log, and do the paper's gains meet Remark 4 and track?"""),
        md("""
## Set-up

* Identification: `data/piezo_multisine.csv` (a synthetic multisine log, see `data/README.md`),
  model `piezo_boucwen` driven by the applied voltage (`input=u`).  M is fixed to 1: only the ratios
  of M, D, F, mu1, mu2 to M are identifiable from a displacement log.
  The fit is judged by its residuals and then on a second experiment, `data/piezo_validation.csv`
  (another input and noise realisation, from a simulator written outside idkit, starting in
  motion; see `data/README.md`).  `piezo_multisine_v.csv` is not one: it is the same run with a
  velocity column.
* Closed loop: `design/li2020_piezo_sf.toml`, 20 s, the proposed SF controller, the same with
  h = 0.01, the bounded-disturbance variant and a PID.  The transient window is 5 s.
* `idkit.certify` checks the 12 Remark 4 conditions and searches a verified gain box."""),
        code(SETUP),
        md("## Results\n\n### Identification"),
        code('''result = idkit.identify("piezo_boucwen", ROOT / "data" / "piezo_multisine.csv", options={"input": "u"},
                        fixed={"M": 1.0}, out=OUT / "piezo_result.json")
print(result.summary())'''),
        md("Estimates with their 95 % intervals, each in its own unit:"),
        code('''result.plot()'''),
        md("""
The fit against the data: the model simulated with the estimates on the same voltage, and the
residual with its autocorrelation (inside the green band: white, nothing left unexplained)."""),
        code('''import json

pred = idkit.predict("piezo_boucwen", OUT / "piezo_result.json", ROOT / "data" / "piezo_multisine.csv")
doc = json.loads((OUT / "piezo_result.json").read_text())  # the residual analysis of the fit
display(pred.plot(noise_std=result.info.get("noise_std")))
pred.plot_residuals(analysis=(doc.get("residuals") or {}).get("datasets", [{}])[0].get("outputs"))'''),
        md("""
On the second experiment (its initial state fitted from its first samples, the parameters held) the
RMSE is that log's noise level (sigma_x = 5e-3 m), as on the estimation log:"""),
        code('''val = idkit.predict("piezo_boucwen", OUT / "piezo_result.json", ROOT / "data" / "piezo_validation.csv")
print(val.summary())'''),
        md("### Closed loop at the paper's SF gains"),
        code('''runs = idkit.simulate(DESIGN / "li2020_piezo_sf.toml")
runs.metrics_table()'''),
        code('''run, res = runs[0]
res.plot(["x", "xd", "e", "u"], run=run)'''),
        code('''runs.plot(["e"], title="Tracking error: the proposed SF controller against its comparators")'''),
        md("### Remark 4 and the certified gain box"),
        code('''cert = idkit.certify(DESIGN / "li2020_piezo_sf.toml")
print("verdict:", cert.verdict)
display(cert.conditions_table())
cert.box_table({g.name: g.unit for g in run.controller.gains})'''),
        code('''problem = idkit.load_design(DESIGN / "li2020_piezo_sf.toml").problem()
for f in idkit.plot_gain_slices(problem, cert.data["gain_set"]["box"], OUT / "li2020_slices", n_grid=60, max_pairs=6)[-1:]:
    display(Image(filename=f))'''),
        md("""
## Interpretation

Verdicts of [docs/reproductions.md](../docs/reproductions.md) and
[reproductions/li2020.md](../docs/reproductions/li2020.md):

| claim | verdict | reason |
|---|---|---|
| Remark 4 holds at the SF gains | **reproduced** | all 12 conditions proved in ball arithmetic; verified box c1 in [0.002, 4.38], c2 in [0.086, 188.3], K in [2.16, 109.5], Kv in [0.50, 1.50]; the upper faces of c1, c2, K are the search's cap, not a condition (the slice shows Remark 4.a/4.b bounding K and Kv) |
| Figs. 1/3: SF tracks well, better than the comparators | **reproduced** for the two comparators we have | max \\|e\\| on [5, 20] s: proposed 0.036 m, bounded-disturbance 0.051 m, PID 0.066 m (table above) |
| "h = 0.01 gives almost identical results" | **reproduced** | 0.0363 against 0.0361 m |
| Figs. 4/6: the output-feedback design is effective | **not reproduced** (other notebook run: `design/li2020_piezo_of.toml`) | Remark 5 forces sigma_M > 111, whose leakage drags M_hat from 0.6 to 0.07 |

The identification fits the log at its noise level (see the residual figure), which is what
makes the identified ranges usable in the certificate (`idkit certify --params`)."""),
        md("""
## What to try next

* `idkit certify design/li2020_piezo_sf.toml --params out/notebooks/piezo_result.json`: Remark 4
  over the identified intervals instead of the nominal values.
* `idkit simulate design/li2020_piezo_sf.toml --gains cert.json --out out/box`: the closed loop at
  every corner of the certified box.  The box is proved for Remark 4, not for performance: the
  command prints the spread of every figure over the corners, and some corners track far worse
  than the design point.
* The output-feedback design: `idkit certify design/li2020_piezo_of.toml` (Remark 5 and beta)."""),
    ])


# ------------------------------------------------------------------------------------------ teleop
def teleop() -> nbformat.NotebookNode:
    """Paper 003: bilateral teleoperation with BNFTSMC."""
    return _nb([
        md("""
# Bilateral teleoperation with barrier non-singular fast terminal sliding mode control

## Question

Paper 003 claims tracking errors of order 1e-5 rad for a two-link master/slave pair with
time-varying communication delays and dead-zones (Figs. 4-5), guaranteed by Theorems 1-2.  Does
the scheme reach that accuracy with the printed gains, and is it the scheme or the gains?"""),
        md("""
## Set-up

* `design/teleop_bnftsmc.toml`: the proposed BNFTSMC and a PD baseline with the same gains; the
  paper's garbled gains diag[9090], diag[2223] are read as (90, 90), (22, 23) (the choice is written
  in the design file).  Horizon 5 s here (the design file runs 20 s; the errors settle within 2 s).
* `idkit.certify` checks the hypotheses of Theorems 1-2 (the gain-box search is skipped: it is long
  for 28 conditions)."""),
        code(SETUP),
        md("## Results\n\n### Closed loops"),
        code('''runs = idkit.simulate(DESIGN / "teleop_bnftsmc.toml", overrides=["simulation.t_final=5"])
runs.metrics_table()'''),
        code('''run, res = runs[0]
runs.plot(["e_m1", "e_s1"], title="Tracking errors of joint 1: BNFTSMC against the PD with the same gains")'''),
        md("All eight plant states of the proposed run, grouped by unit:"),
        code('''res.plot(run=run)'''),
        md("### Theorems 1-2"),
        code('''cert = idkit.certify(DESIGN / "teleop_bnftsmc.toml", box=False)
print("verdict:", cert.verdict)
for f in cert.data["findings"][:5]:
    print("-", f)
cert.conditions_table().head(12)'''),
        md("""
## Interpretation

Verdicts of [docs/reproductions.md](../docs/reproductions.md) and
[reproductions/teleop.md](../docs/reproductions/teleop.md):

| claim | verdict | reason |
|---|---|---|
| Figs. 4-5: errors of order 1e-5 | **not reproduced** under the reading (90, 90), (22, 23) | the errors after the 2 s transient are of order 1e-3 to 1e-2 rad (table above; over the full 20 s the docs measure e_m1 6.0e-3, e_s1 1.2e-2 rad), and the PD baseline with the same gains comes within about 15 % of them. Read as single numbers (9090, 2223) the errors are of order 1e-5, but then the PD does as well: the accuracy is the gains', not the scheme's |
| Theorems 1-2, ultimate sets (31)/(56) | the proof holds but bounds nothing near the claim | the hypotheses hold (certified), but the re-derived rate gives \\|e\\| <= 7.07 rad |
| (10)/(35) are C^1 at \\|e\\| = epsilon | **reproduced** | value and slope continuous for every sigma, omega, epsilon |"""),
        md("""
## What to try next

* Run the other reading of the gains: `idkit simulate design/teleop_bnftsmc.toml --set ...`
  with (9090, 2223) at dt = 2e-5 s, and compare with the PD again.
* `idkit certify design/teleop_bnftsmc.toml` with the box search, for the gains that keep the
  hypotheses."""),
    ])


# ------------------------------------------------------------------------------------------ ehs
def ehs() -> nbformat.NotebookNode:
    """Paper 004: pump-controlled electro-hydraulic system, the full pipeline."""
    return _nb([
        md("""
# Pump-controlled electro-hydraulic system: identify -> certify -> simulate

## Question

Paper 004 claims sub-millimetre tracking with its integrated backstepping (IBS) and gives gain
conditions on k3 and l3 that must hold over the parameter ranges of Table 3.  Do the paper's gains
k3 = 0.21, l3 = 140 satisfy them, and which gains are safe once the plant is identified from a
log?"""),
        md("""
## Set-up

The flagship study `design/pipeline_ehs.toml` (also `make demo`, `idkit run`):

1. identify V10, V20, D1, beta_e from `data/ehs_random.csv` (the other parameters held);
2. certify the k3 / l3 conditions over the identified 95 % intervals instead of Table 3's ranges,
   which gives a verified (k3, l3) box;
3. simulate the IBS closed loop at the paper's gains with the plant at the identified values
   (4 s), then a Monte Carlo of 500 samples over the identified uncertainty with (k3, l3) drawn
   from the box (2 s each: one period after the 1 s transient; the pipeline file states why);
4. write the report (`out/notebooks/ehs_study/report.html`), whose figures are shown below."""),
        code(SETUP),
        md("## Results\n\n### The pipeline"),
        code('''study = idkit.run_pipeline(DESIGN / "pipeline_ehs.toml", OUT / "ehs_study", force=True, progress=False,
                     log=lambda line: None)
print("report:", study.report.relative_to(ROOT))'''),
        code('''study.identified.to_pandas().query("not fixed")'''),
        code('''display(Image(filename=str(OUT / "ehs_study" / "fit.png")))
Image(filename=str(OUT / "ehs_study" / "residuals.png"))'''),
        md("""
The pressures' NRMSE (about 80 %) is not a failed fit: their RMSE equals the noise level and the
measured pressures vary by little more than the noise (the report explains it line by line)."""),
        code('''cert = study.cert
print("verdict:", cert.verdict)
display(cert.conditions_table())
cert.box_table()'''),
        code('''Image(filename=str(OUT / "ehs_study" / "nominal_tracking.png"))'''),
        code('''s = study.montecarlo["summary"]
print(f"{study.montecarlo['n']} samples; finite {100 * s['finite']:.1f} %")
for n, c in s["constraints"].items():
    print(f"constraint {n} <= {c['limit']} m: met by {100 * c['fraction_met']:.1f} % (worst {c['worst']:.4g} m)")
for n, c in s["tracking"].items():
    print(f"max |{n}| after the transient <= {c['bound']} m: met by {100 * c['fraction_met']:.1f} % "
          f"(worst {c['worst']:.3g} m)")
display(Image(filename=str(OUT / "ehs_study" / "mc_tracking.png")))
Image(filename=str(OUT / "ehs_study" / "mc_gains.png"))'''),
        md("### The paper's own ranges (Table 3), for comparison"),
        code('''paper = idkit.certify(DESIGN / "ehs_ibs.toml", box=False)
print("verdict on Table 3's ranges:", paper.verdict)
paper.conditions_table()'''),
        md("""
## Interpretation

Verdicts of [docs/reproductions.md](../docs/reproductions.md) and
[reproductions/ehs.md](../docs/reproductions/ehs.md):

| claim | verdict | reason |
|---|---|---|
| k3 > Delta_f4dot/(2 f3min), l3 > Delta_f4dot/(2 f4min) at k3 = 0.21, l3 = 140 | **refuted on the paper's ranges, holds on the identified ones** | over Table 3's box l3 needs > 591.5 (fails, margin -451.5, the last table); on the identified 95 % intervals l3 needs only > 1.31, and the box l3 in [2.0, 1533] is verified |
| chirp / sine tracking of the rig (+-0.04 / +-0.3 mm) | **not comparable** | a simulation is not the rig; with the model at the identified values the adaptive IBS cancels the plant almost exactly (errors ~1e-10 m), so the Monte Carlo shows the certified gains are safe to run, not robustness to mismatch; under a perturbed plant the ordering IBS < DBS < PID holds |
| multi-step with load: 0.015 mm | **not reproduced** | the load, which (14) cannot represent, leaves a mm-level error |

The chain is the point: the identification's intervals are narrow enough (about 1 %) that the
conditions the paper's own ranges refute become provable, and every gain drawn from the certified
box met the 1 mm requirement."""),
        md("""
## What to try next

* `idkit run design/pipeline_ehs.toml --out out/demo --set montecarlo.samples=2000`.
* A robustness study: perturb the plant against the controller's model (`--set plant.*` of
  [reproductions/ehs.md](../docs/reproductions/ehs.md) row 3m) and rerun the Monte Carlo.
* `idkit simulate design/ehs_ibs_steps.toml`: the multi-step case with load."""),
    ])


# ------------------------------------------------------------------------------------------ overview
def overview() -> nbformat.NotebookNode:
    """The identify -> certify -> simulate walk-through on the EHS, and the five papers' verdicts."""
    return _nb([
        md("""
# idkit overview: identify -> certify -> simulate

## Question

A user has a CSV log of a pump-controlled electro-hydraulic actuator (paper 004) and a controller
from a paper.  Which plant parameters does the log give, with what confidence; which controller
gains are then *proved* to satisfy the paper's stability conditions; and what does the closed
loop do at those gains?  This notebook walks the three steps by hand with idkit's Python API
(`idkit run` does the same in one command and writes a report; see `ehs_ibs.ipynb`)."""),
        md("""
## Set-up

* Log `data/ehs_random.csv`: 20 s at 2 ms of input voltage u, position x, velocity v and chamber
  pressures P1, P2 (synthetic, from the model at Section 4's values with noise; `data/README.md`).
* Model `ehs_pump` (`idkit describe ehs_pump` lists its states, parameters and units).
* Design `design/ehs_ibs_sine.toml`: the IBS controller on a 20 mm, 0.5 Hz sine."""),
        code(SETUP),
        md("""
## Results

### 1. Identify

The four parameters the certificate needs are fitted; the others stay at the model's nominal
values.  The log was made with a first-order hold, so `hold="foh"`."""),
        code('''result = idkit.identify("ehs_pump", ROOT / "data" / "ehs_random.csv", free=["V10", "V20", "D1", "beta_e"],
                        hold="foh", max_iter=50, out=OUT / "ehs_result.json")
print(result.summary())'''),
        code('''result.plot()'''),
        md("""
Measured against simulated.  x and v are fitted to 0.02 % and 0.3 % NRMSE; the pressures read
80 % but their RMSE equals the noise level: the measured pressures vary little more than their
noise, so the NRMSE there measures the noise, not the model."""),
        code('''pred = idkit.predict("ehs_pump", OUT / "ehs_result.json", ROOT / "data" / "ehs_random.csv", hold="foh")
pred.plot(noise_std=result.info.get("noise_std"))'''),
        md("""
### 2. Certify

The identified 95 % intervals replace Table 3's parameter ranges in the conditions on k3 and l3;
`idkit.certify` proves each condition in ball arithmetic over those intervals and searches a
verified gain box."""),
        code('''cert = idkit.certify(DESIGN / "ehs_ibs_sine.toml", params=OUT / "ehs_result.json", out=OUT / "ehs_cert.json")
print("verdict:", cert.verdict)
display(cert.conditions_table())
cert.box_table()'''),
        md("""
### 3. Simulate

The IBS closed loop at the paper's gains, the plant at the identified values, 4 s at 5e-5 s
(the step the certified box needs: at the design file's 2e-4 s, k3 > 1 leaves RK4's stability
region)."""),
        code('''sims = idkit.simulate(DESIGN / "ehs_ibs_sine.toml", params=OUT / "ehs_result.json",
                      overrides=["simulation.t_final=4", "simulation.dt=5e-5"])
(run, res), *others = sims
sims.select(lambda label: label == run.label).metrics_table()'''),
        code('''res.plot(["x", "xd", "e", "u"], run=run)'''),
        md("""
### The five papers at a glance

The certificate verdict of each paper's conditions at its own design point (no box search):"""),
        code('''rows = []
for f in ["li2020_piezo_sf.toml", "do2020_seat_control1.toml", "sun2018_blf.toml", "teleop_bnftsmc.toml",
          "ehs_ibs.toml"]:
    c = idkit.certify(DESIGN / f, box=False)
    failing = [x["id"] for x in c.data["conditions"] if x["holds"] is False]
    rows.append({"design": f, "verdict": c.verdict, "failing conditions": ", ".join(failing) or "none"})
pd.DataFrame(rows)'''),
        md("""
## Interpretation

* The log determines V10, V20, D1 and beta_e to about 1 % (D1 to 0.01 %), and the residuals are
  white: nothing in the log is left unexplained.
* On those intervals the k3 and l3 conditions are proved, with a verified box around the paper's
  gains; on the paper's own Table 3 ranges the l3 condition fails
  ([docs/reproductions.md](../docs/reproductions.md): "refuted on the paper's ranges, holds on
  identified ones").
* The closed loop at the identified plant tracks far below a micrometre (the metrics table): the
  model-based IBS cancels a plant it knows exactly.  That shows the gains are safe to run, not robustness to model mismatch.
* Across the papers, the verdicts of the last table are those of docs/reproductions.md: Li 2020's
  Remark 4 holds; Do 2020's Riccati equations and Sun 2018's Theorem 1 hypothesis are refuted;
  the teleoperation hypotheses hold (their bound is loose); the EHS conditions fail on Table 3."""),
        md("""
## What to try next

* `idkit run design/pipeline_ehs.toml --out out/demo`: the same chain with a Monte Carlo over the
  identified uncertainty and gains from the box, and an HTML report.
* The per-paper studies: `li2020_piezo.ipynb`, `do2020_seat.ipynb`, `sun2018_blf.ipynb`,
  `teleop.ipynb`, `ehs_ibs.ipynb`.
* Your own plant: `docs/your_own_plant.md`."""),
    ])


NOTEBOOKS: dict[str, Callable[[], nbformat.NotebookNode]] = {
    "overview": overview, "sun2018_blf": sun2018, "do2020_seat": do2020, "li2020_piezo": li2020,
    "teleop": teleop, "ehs_ibs": ehs}


def build(name: str) -> nbformat.NotebookNode:
    """The notebook ``name`` without outputs, with stable cell ids."""
    nb = NOTEBOOKS[name]()
    for i, cell in enumerate(nb.cells):
        cell.id = f"{name}-{i:02d}"
    return nb


def cells_sha256(nb: Any) -> str:
    """Hash of the cells' types and sources (outputs and metadata excluded)."""
    h = hashlib.sha256()
    for c in nb.cells:
        h.update(c.cell_type.encode() + b"\0" + c.source.encode() + b"\0")
    return h.hexdigest()


def source_hash(path: Path) -> str:
    """Hash of a module's code: its AST without docstrings (comments and docstrings do not count)."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr) \
                and isinstance(getattr(body[0], "value", None), ast.Constant) and isinstance(body[0].value.value, str):
            node.body = body[1:] or [ast.Pass()]
    return hashlib.sha256(ast.dump(tree, include_attributes=False).encode()).hexdigest()[:16]


_MODULES_CELL = ("import sys as _s, json as _j\n"
                 "print(_j.dumps(sorted({m.__file__ for n, m in list(_s.modules.items()) "
                 "if n.split('.')[0] == 'idkit' and getattr(m, '__file__', None)})))")


def execute(nb: nbformat.NotebookNode, timeout: int = 1800) -> list[str]:
    """Execute ``nb`` in place from ``notebooks/``; returns the idkit module files it imported."""
    import nbclient

    probe = new_code_cell(_MODULES_CELL)
    nb.cells.append(probe)
    client = nbclient.NotebookClient(nb, timeout=timeout, kernel_name="python3", record_timing=False,
                                     resources={"metadata": {"path": str(OUT)}})
    try:
        client.execute()
    finally:
        nb.cells.pop()
    text = "".join(o.get("text", "") for o in probe.outputs if o.get("output_type") == "stream")
    return json.loads(text.strip().splitlines()[-1])


def main(names: list[str] | None = None) -> None:
    """Build, execute and write the notebooks ``names`` (default: all)."""
    OUT.mkdir(exist_ok=True)
    for name in names or list(NOTEBOOKS):
        nb = build(name)
        nbformat.validate(nb)
        files = execute(nb)
        sources = {}
        for f in files:
            p = Path(f).resolve()
            try:
                rel = p.relative_to(ROOT)
            except ValueError:
                continue  # an installed idkit outside the tree: not tracked
            sources[rel.as_posix()] = source_hash(p)
        nb.metadata["idkit"] = {"generator": "scripts/make_notebooks.py", "cells_sha256": cells_sha256(nb),
                                "sources": dict(sorted(sources.items()))}
        path = OUT / f"{name}.ipynb"
        tmp = path.with_suffix(".ipynb.part")
        nbformat.write(nb, str(tmp))
        tmp.replace(path)
        print(f"wrote {path.relative_to(ROOT)} ({len(sources)} idkit modules recorded)", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or None)
