"""Review of ``idkit design-experiment`` (issue 19): defects found by a hostile user, each pinned by a test.

- an exception raised inside IPOPT's callbacks (Ctrl-C, SIGTERM, a bug) was swallowed by CasADi and
  the half-optimised input was written as the design (status ``NonIpopt_Exception_Thrown``, exit 0);
- ``--levels -5``, ``--seed -3`` and ``--max-iter -1`` ended in a traceback instead of one line, exit 2;
- ``--robust samples:0`` was accepted (a robust design over no sample).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from idkit.errors import DataError
from idkit.experiment.basis import Limits
from idkit.experiment.design import DesignRequest, design
from idkit.experiment.optimize import ipopt_minimize
from idkit.model import ModelBuilder


def _first_order():
    b = ModelBuilder("first_order")
    x = b.state("x")
    u = b.input("u")
    a = b.parameter("a", 2.0, lower=0.1, upper=10.0, scale="log")
    g = b.parameter("g", 1.0, lower=0.1, upper=10.0, scale="log")
    b.ode("x", -a * x + g * u)
    b.output("y", x)
    return b.build()


def _request(**kw) -> DesignRequest:
    args = dict(values={}, free=None, fixed={}, noise={"y": 0.01}, duration=4.0, dt=0.02,
                limits=Limits(-1.0, 1.0, None), state_limits={}, kind="D", basis="multisine", band=None,
                levels=None, robust=0, seed=0, sample_sd=None)
    args.update(kw)
    return DesignRequest(_first_order(), **args)


@pytest.mark.parametrize("exc", [KeyboardInterrupt, RuntimeError])
def test_an_exception_inside_the_ipopt_callbacks_is_raised_not_swallowed(exc) -> None:
    calls = {"n": 0}

    def fun(z: np.ndarray) -> np.ndarray:
        calls["n"] += 1
        if calls["n"] > 3:
            raise exc("stop")
        return np.array([float(np.sum((z - 0.3) ** 2))])

    def jac(z: np.ndarray) -> np.ndarray:
        return (2 * (z - 0.3))[None, :]

    z0 = np.zeros(2)
    with pytest.raises(exc):
        ipopt_minimize(fun, jac, 0, z0, -np.ones(2), np.ones(2), np.zeros((0, 2)), np.zeros(0), np.zeros(0))


def test_ipopt_minimize_still_solves_a_known_quadratic() -> None:
    def fun(z: np.ndarray) -> np.ndarray:
        return np.array([float(np.sum((z - np.array([0.3, 2.0])) ** 2))])

    def jac(z: np.ndarray) -> np.ndarray:
        return (2 * (z - np.array([0.3, 2.0])))[None, :]

    sol = ipopt_minimize(fun, jac, 0, np.zeros(2), -np.ones(2), np.ones(2), np.zeros((0, 2)), np.zeros(0), np.zeros(0))
    assert np.allclose(sol["z"], [0.3, 1.0], atol=1e-5)  # the upper bound of z[1] is active


@pytest.mark.parametrize("kw, needle", [({"levels": -5, "basis": "piecewise-constant"}, "--levels"),
                                        ({"levels": 0, "basis": "piecewise-constant"}, "--levels"),
                                        ({"seed": -3}, "--seed")])
def test_bad_levels_and_seed_are_one_line_data_errors(kw, needle) -> None:
    with pytest.raises(DataError, match=needle):
        _request(**kw)


def test_negative_max_iter_is_a_data_error() -> None:
    with pytest.raises(DataError, match="--max-iter"):
        design(_request(), max_iter=-1)


def test_robust_with_no_sample_is_refused() -> None:
    from idkit.cli.design_experiment import _robust

    with pytest.raises(DataError, match="samples:N"):
        _robust("samples:0")
    assert _robust("samples:3") == 3 and _robust(None) == 0


def test_ctrl_c_while_ipopt_itself_runs_is_raised_not_turned_into_a_status() -> None:
    """SIGINT arriving inside IPOPT (C++): CasADi's own interrupt check stops the solver with
    ``NonIpopt_Exception_Thrown``; that must end the run, not hand back a half-optimised point."""
    import os
    import signal
    import threading

    n = 600
    rng = np.random.default_rng(0)
    A = rng.standard_normal((n, n))
    target = rng.uniform(-0.5, 0.5, n)

    def fun(z: np.ndarray) -> np.ndarray:
        return np.array([float(np.sum((z - target) ** 4))])

    def jac(z: np.ndarray) -> np.ndarray:
        return (4 * (z - target) ** 3)[None, :]

    timer = threading.Timer(0.2, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            ipopt_minimize(fun, jac, 0, np.zeros(n), -np.ones(n), np.ones(n), A, np.full(n, -50.0), np.full(n, 50.0),
                           max_iter=100000)
    finally:
        timer.cancel()


def test_an_information_that_overflows_under_every_input_is_a_data_error_not_a_traceback() -> None:
    # sigma = 1e-300: F ~ 1/sigma^2 overflows for every baseline (was AttributeError: 'float' object has no attribute 'T')
    with pytest.raises(DataError, match="not finite"):
        design(_request(noise={"y": 1e-300}), max_iter=5)


_PLANT = f"""import sys

sys.path.insert(0, {str(Path(__file__).parent)!r})
from test_experiment_review import _first_order


def build():
    return _first_order()
"""


def test_negative_numbers_in_exponent_form_are_read_as_values(tmp_path) -> None:
    # argparse took "-1e-1" for an option ("argument --u-min: expected one argument")
    from idkit.cli.design_experiment import main

    plant = tmp_path / "plant.py"
    plant.write_text(_PLANT)
    with pytest.raises(DataError, match=r"--u-min -0.1 >= --u-max -0.2"):
        main(["--model", str(plant), "--noise", "y=0.01", "--duration", "4", "--dt", "0.02", "--u-min", "-1e-1",
              "--u-max", "-2E-1", "--no-progress", "--out", str(tmp_path / "out")])
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("noise", [{"y": "abc"}, [1, 2], {"y": -1.0}, {"y": True}])
def test_a_bad_noise_level_in_the_result_file_names_the_file_and_key(tmp_path, noise) -> None:
    import json

    from idkit.api import design_experiment

    plant = tmp_path / "plant.py"
    plant.write_text(_PLANT)
    res = {"model": "first_order", "parameters": {"a": {"value": 2.0, "std": 0.01, "ci95": [1.98, 2.02]},
                                                  "g": {"value": 1.0, "std": 0.01, "ci95": [0.98, 1.02]}},
           "x0": [0.0], "info": {"noise_std": noise}}
    path = tmp_path / "result.json"
    path.write_text(json.dumps(res))
    with pytest.raises(DataError, match=r"result\.json.*noise_std"):
        design_experiment(str(plant), params=str(path), duration=4.0, dt=0.02, u_min=-1.0, u_max=1.0)


def _offset_model():
    b = ModelBuilder("offset")
    x = b.state("x")
    u = b.input("u")
    a = b.parameter("a", 1.0, lower=0.1, upper=10.0, scale="log")
    d0 = b.parameter("d0", 0.0, lower=-1.0, upper=1.0)
    b.ode("x", -a * x + u + d0)
    b.output("y", x)
    return b.build()


def test_a_parameter_whose_value_is_zero_gives_no_bogus_relative_sd_and_no_warning() -> None:
    import warnings

    req = DesignRequest(_offset_model(), values={}, free=None, fixed={}, noise={"y": 0.01}, duration=4.0, dt=0.02,
                        limits=Limits(-1.0, 1.0, None), state_limits={}, kind="D", basis="multisine", band=None,
                        levels=None, robust=0, seed=0, sample_sd=None)
    res = design(req, max_iter=5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        doc = res.to_json()
        res.plot()
    df = res.to_pandas()
    # was 6e146: sd / 1e-300 for d0 = 0
    assert doc["designed"]["geometric_mean_relative_sd"] is None
    assert doc["designed"]["predicted_relative_sd"]["d0"] is None
    assert doc["designed"]["predicted_relative_sd"]["a"] == pytest.approx(df.loc["a", "sd_designed"] / 1.0)
    for b in res.baselines:  # the improvement is the geometric mean of the sd ratios (independent of the values)
        ratio = float(np.exp(np.mean(np.log(df[f"sd_{b.name}"] / df["sd_designed"]))))
        assert res.improvement[b.name] == pytest.approx(ratio, rel=1e-9)


def test_a_band_that_holds_no_harmonic_of_the_record_is_refused() -> None:
    # 0.3-0.45 Hz over 4 s: harmonics are multiples of 0.25 Hz, none inside (was ZeroDivisionError)
    with pytest.raises(DataError, match="--band.*harmonic"):
        _request(band=(0.3, 0.45))
    assert _request(band=(0.2, 0.3)).band == (0.2, 0.3)  # holds 0.25 Hz


def _thermal():
    b = ModelBuilder("thermal")
    T = b.state("T")
    P = b.input("P")
    C = b.parameter("C", 10.0, lower=1.0, upper=100.0)
    R = b.parameter("R", 2.0, lower=0.1, upper=20.0)
    b.ode("T", (P - T / R) / C)
    b.output("temp", T)
    return b.build()


def test_limits_missed_only_at_the_centre_input_are_not_called_infeasible_for_every_input() -> None:
    # P = 0 keeps T = 0 inside [-0.5, 0.5]; only inputs about the centre P = 0.5 (T -> 1) leave it
    req = DesignRequest(_thermal(), values={}, free=None, fixed={}, noise={"temp": 0.01}, duration=100.0, dt=0.5,
                        limits=Limits(0.0, 1.0, None), state_limits={"T": (-0.5, 0.5)}, kind="D",
                        basis="multisine", band=None, levels=None, robust=0, seed=0, sample_sd=None)
    with pytest.raises(DataError) as e:
        design(req, max_iter=5)
    msg = str(e.value)
    assert "no input of these amplitude limits" not in msg
    assert "centre" in msg and "0.5" in msg and "--u-min" in msg


def test_a_given_state_limit_narrows_the_declared_one_and_never_widens_it():
    """--state-limit x1=-1:1 on the EHS keeps the declared stroke |x1| <= 0.15 m (it used to replace it)."""
    from idkit.errors import DataError
    from idkit.experiment.design import _state_limits
    from idkit.models import get_model

    model = get_model("ehs_pump")
    stroke = next(s.limit for s in model.states if s.name == "x1")
    assert stroke is not None and stroke > 0
    lims = {lim.state: (lim.lower, lim.upper) for lim in _state_limits(model, {"x1": (-1.0, 1.0)})}
    assert lims["x1"] == (-stroke, stroke)
    lims = {lim.state: (lim.lower, lim.upper) for lim in _state_limits(model, {"x1": (-0.02, 0.5)})}
    assert lims["x1"] == (-0.02, stroke)
    with pytest.raises(DataError, match="only narrows"):
        _state_limits(model, {"x1": (0.2, 0.3)})
