"""Experiment design (``idkit design-experiment``): wall time of the piezo and EHS designs, and the exact
adjoint gradient against a finite-difference gradient over the same coefficients, measured in one run.

    .venv/bin/python benchmarks/bench_experiment.py [--skip-ehs]

Cases (targets of issue 19: piezo <= 30 s, EHS <= 120 s on 2 cores):

1. piezo_boucwen (``input="u"``), M fixed (the scale symmetry), 7 free, x noise 5e-3, 10 s at 2 ms,
   |u| <= 2.5 V, D-optimal multisine (100 coefficients), 60 IPOPT iterations;
2. ehs_pump, the default 8 free, noise x 1e-6 m, v 1e-5 m/s, P1 and P2 1e3 Pa, 20 s at 2 ms,
   |u| <= 4 V, stroke |x1| <= 0.15 m (declared), D-optimal piecewise-constant input, 40 IPOPT iterations.

Each design runs twice in the process: the first may compile the information blocks and their
adjoints (C, cached by a structural key); the second shows the cached cost.  The baseline of the
gradient row is the forward difference over the coefficients (one forward pass per coefficient) of the
same criterion, on the same record: the ratio is what the adjoint saves per IPOPT iteration.
Figures are wall-clock on a shared 2-core machine and noisy under load.
"""
from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np

from idkit.api import design_experiment
from idkit.experiment.basis import Limits, MultisineBasis
from idkit.experiment.criteria import criterion
from idkit.experiment.fisher import FisherEngine
from idkit.models import get_model

PIEZO = dict(model="piezo_boucwen", options={"input": "u"}, fixed={"M": 1.0}, noise={"x": 5e-3}, duration=10.0,
             dt=0.002, u_min=-2.5, u_max=2.5, max_iter=60)
EHS = dict(model="ehs_pump", noise={"x": 1e-6, "v": 1e-5, "P1": 1e3, "P2": 1e3}, duration=20.0, dt=0.002,
           u_min=-4.0, u_max=4.0, basis="piecewise-constant", max_iter=40)


def _timed(label: str, kw: dict[str, Any]) -> None:
    for run in ("first (may compile)", "cached"):
        t0 = time.perf_counter()
        c0 = time.process_time()
        res = design_experiment(**kw)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        imp = ", ".join(f"{k} {v:.3g}x" for k, v in res.improvement.items())
        print(f"{label:6s} {run:20s} wall {wall:7.1f} s  cpu {cpu:7.1f} s  predicted improvement {imp}; "
              f"IPOPT {res.solver['status']} after {res.solver['iterations']} iterations", flush=True)


def _gradient_ratio() -> None:
    m = get_model("piezo_boucwen", input="u")
    t = np.arange(5000) * 0.002
    basis = MultisineBasis(t, (0.1, 5.0), Limits(-2.5, 2.5))
    free = ["D", "F", "mu1", "mu2", "beta", "chi", "n"]
    eng = FisherEngine(m, t, "bandlimited", 1, free, np.ones(3, bool), ["x"], np.array([5e-3]))
    z = basis.start(np.random.default_rng(0))
    p, x0 = m.parameters.nominal, np.zeros(3)

    def crit(zz: np.ndarray) -> float:
        return criterion(eng.forward(basis.samples(zz), p, x0)["F"], len(free), "D")[0]

    t0 = time.perf_counter()
    fw = eng.forward(basis.samples(z), p, x0)
    g = basis.Phi.T @ eng.gradient(fw, criterion(fw["F"], len(free), "D")[1])
    t_adj = time.perf_counter() - t0
    t0 = time.perf_counter()
    c0, h = crit(z), 1e-6
    fd = np.array([(crit(z + h * e) - c0) / h for e in np.eye(z.size)])
    t_fd = time.perf_counter() - t0
    err = float(np.max(np.abs(fd - g)) / np.max(np.abs(g)))
    print(f"gradient of the D criterion over {z.size} coefficients (piezo, 5000 samples): adjoint {t_adj:.2f} s, "
          f"forward differences {t_fd:.2f} s: {t_fd / t_adj:.0f}x; max difference {err:.1e} of the largest entry",
          flush=True)


if __name__ == "__main__":
    _gradient_ratio()
    _timed("piezo", PIEZO)
    if "--skip-ehs" not in sys.argv:
        _timed("ehs", EHS)
