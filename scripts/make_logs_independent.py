"""Generate the bundled logs that idkit did *not* make: plain-scipy simulators, starts away from the defaults.

Run from the repository root::

    .venv/bin/python scripts/make_logs_independent.py

The simulators are ``tests/independent_sims.py`` (no idkit import; DOP853 /
LSODA with tight tolerances, analytic inputs).  Writes:

* ``data/piezo_validation.csv`` (t, u, x): piezo stage (000, Section IV
  values), a *different experiment* from ``piezo_multisine.csv``: another
  multisine (0.1-5 Hz, peak 2.0 V, seed 7301), another noise realisation
  (sigma 5e-3 m), recorded from 1.3 s after the stage started at rest, so the
  log starts at ``x, x', theta`` away from zero;
* ``data/ehs_from_rest.csv`` (t, u, x, v, P1, P2): the EHS of 004 with
  parameters 10-25 % off Section 4's values (listed in data/README.md), at
  rest at ``x = 0.01 m`` with both chambers precharged to 2 bar, 20 s at 2 ms,
  sum-of-sinusoids input (seed 7402);
* ``data/ehs_from_rest_validation.csv``: the same plant, another input and
  noise realisation (seed 7403), starting at ``x = -0.02 m``, 3 bar.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
import independent_sims as S  # noqa: E402

DATA = ROOT / "data"
EHS_SEED = 7402


def write_csv(path: Path, cols: dict[str, np.ndarray]) -> None:
    """Write columns with 10 significant digits through a temporary file."""
    names = list(cols)
    tmp = path.with_suffix(".tmp")
    np.savetxt(tmp, np.column_stack([cols[n] for n in names]), delimiter=",", header=",".join(names),
               comments="", fmt="%.10g")
    tmp.replace(path)


def main() -> int:
    """Write the three logs and print the EHS truth."""
    L = S.piezo_log(7301, T=10.0, dt=1e-3, peak=2.0, pre=1.3)
    write_csv(DATA / "piezo_validation.csv", {"t": L["t"], "u": L["u"], "x": L["x"]})
    print("wrote piezo_validation.csv; state at the first sample", L["state0"])
    truth = S.ehs_truth(EHS_SEED)
    E = S.ehs_log(EHS_SEED, params=truth)
    write_csv(DATA / "ehs_from_rest.csv", {k: E[k] for k in ("t", "u", "x", "v", "P1", "P2")})
    V = S.ehs_log(EHS_SEED + 1, params=truth, x0=-0.02, p_charge=3e5)
    write_csv(DATA / "ehs_from_rest_validation.csv", {k: V[k] for k in ("t", "u", "x", "v", "P1", "P2")})
    print("wrote ehs_from_rest.csv and ehs_from_rest_validation.csv; truth:",
          {k: float(f"{v:.6g}") for k, v in truth.items()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
