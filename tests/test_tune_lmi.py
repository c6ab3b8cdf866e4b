"""LMI synthesis of a state feedback (``[tune] start = "lmi"``) against numpy's eigenvalues.

The plant ``x1' = x2, x2' = a x1 - x2 + u`` (a = 2, unstable) is typed here; its linearisation is
``A = [[0, 1], [2, -1]], B = [0, 1]`` by hand, so the decay rate of the synthesised gain is checked
with ``numpy.linalg.eigvals`` on matrices idkit did not make.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

A = np.array([[0.0, 1.0], [2.0, -1.0]])
B = np.array([[0.0], [1.0]])

PLANT = '''
from idkit.model import ModelBuilder


def build():
    b = ModelBuilder("lin2")
    x1 = b.state("x1")
    x2 = b.state("x2")
    u = b.input("u")
    a = b.parameter("a", 2.0, lower=-10.0, upper=10.0)
    b.ode("x1", x2)
    b.ode("x2", a * x1 - x2 + u)
    return b.build()
'''

DESIGN = '''scenario = "generic"
[plant]
model = "plant.py"
[operating_point]
states = { x1 = 0.0 }
[controller]
kind = "lqr"
signal = "x1"
integral = false
q = [1.0, 0.5]
r = [0.2]
[reference]
kind = "constant"
[simulation]
t_final = 6.0
dt = 1e-3
x0 = { x1 = 1.0 }
[tune]
start = "lmi"
lmi_decay = 1.5
method = "cmaes"
max_evaluations = 8
[tune.gains]
K_0_0 = [-50.0, 50.0]
K_0_1 = [-50.0, 50.0]
[tune.objective]
ise = { e = 1.0 }
effort = { u = 0.2 }
'''


def test_lmi_gain_has_the_decay_rate() -> None:
    from idkit.tuning.synthesis import lmi_state_feedback

    for decay in (0.0, 1.5, 4.0):
        K, info = lmi_state_feedback(A, B, decay)
        assert np.max(np.linalg.eigvals(A - B @ K).real) < -decay
        assert info["verdict"] == "certified"


@pytest.mark.slow  # about 20 s on a shared machine (a generic design, certified twice)
def test_lmi_start_in_a_generic_design(tmp_path: Path) -> None:
    import idkit

    (tmp_path / "plant.py").write_text(PLANT)
    (tmp_path / "d.toml").write_text(DESIGN)
    res = idkit.tune(tmp_path / "d.toml", plots=False)
    k0 = res.prep.start
    assert np.max(np.linalg.eigvals(A - B @ k0[None, :]).real) < -1.5
    assert res.record.history[0]["evaluations"] == 1  # the LMI gain is the first candidate
    assert res.to_dict()["start"]["from"] == "lmi"
    assert res.certified and res.tuned["objective"] <= res.record.history[0]["batch_best"] * (1 + 1e-9)


def test_lmi_start_refused_without_a_state_feedback(tmp_path: Path) -> None:
    from idkit.errors import DesignError

    import idkit

    (tmp_path / "plant.py").write_text(PLANT)
    text = DESIGN.replace('kind = "lqr"', 'kind = "pid"\nkp = 5.0\nki = 1.0').replace(
        "K_0_0 = [-50.0, 50.0]\nK_0_1 = [-50.0, 50.0]", "kp = [1.0, 20.0]")
    (tmp_path / "d.toml").write_text(text)
    with pytest.raises(DesignError, match="tune.start"):
        idkit.tune(tmp_path / "d.toml", plots=False)
