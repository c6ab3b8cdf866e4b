"""Paper 004's own online identifier as a baseline beside the batch fit.

When the model is the EHS (``ehs_pump``, physical or control form), ``idkit
identify`` also runs 004's identification observer, eqs. (28)-(31) (the
excitation terms of (35) belong to the closed loop and are not used on an
open-loop log), as implemented in
:func:`idkit.controllers.ehs.run_observer_on_log`, on the same log (the
measured ``x, v, P1, P2`` and the input), from the paper's initialisation
(centres of Table 3's ranges), and reports its final estimates, their
errors relative to the batch estimates, and the observer's own estimation
errors (RMS of ``v - xh2`` and ``x3 - xh3`` over the last quarter of the log).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from idkit.identification.estimator import Dataset, IdentificationResult
from idkit.model import Model

__all__ = ["EHS_MODELS", "online_baseline", "format_baseline"]

#: Model names for which the 004 observer is run.
EHS_MODELS = ("ehs_pump", "ehs_pump_control")


def online_baseline(model: Model, data: Dataset, batch: IdentificationResult | None = None) -> dict[str, Any] | None:
    """Run 004's online identifier on ``data``; ``None`` when ``model`` is not the EHS.

    Parameters
    ----------
    model : Model
        The identified model (only EHS models are handled).
    data : Dataset
        The log (must hold ``x, v, P1, P2`` and the input ``u``).
    batch : IdentificationResult, optional
        Batch result to compare with.

    Returns
    -------
    dict or None
        ``estimates`` (final, by parameter name), ``initial``, ``observer_rmse``
        and ``observer_max_abs`` (``v - xh2`` [m/s], ``x3 - xh3`` [N]),
        ``diverged_at``, ``wall_s`` and, with ``batch``, ``relative_to_batch``
        (``estimate / batch value - 1``); ``error`` (a message) when the
        observer cannot run on this log.
    """
    if model.name not in EHS_MODELS:
        return None
    import time

    from idkit.controllers.ehs import run_observer_on_log
    from idkit.errors import DataError

    sig = {n: np.asarray(v, float) for n, v in data.outputs.items()}
    if model.nu:
        sig["u"] = np.asarray(data.inputs[:, 0], float)
    t0 = time.perf_counter()
    try:
        res = run_observer_on_log(data.time, sig)
    except DataError as exc:
        return {"error": str(exc)}
    out: dict[str, Any] = {
        "method": "004 identification observer (28)-(31)",
        "estimates": {k: float(v) for k, v in res.estimates.items()},
        "initial": {k: float(v) for k, v in res.initial.items()},
        "observer_rmse": {k: float(v) for k, v in res.rmse.items()},
        "observer_max_abs": {k: float(v) for k, v in res.max_abs.items()},
        "diverged_at": res.diverged_at,
        "wall_s": time.perf_counter() - t0,
    }
    if batch is not None:
        out["relative_to_batch"] = {k: float(v / batch.value(k) - 1.0) for k, v in res.estimates.items()
                                    if k in batch.names and batch.value(k) != 0 and math.isfinite(v)}
    return out


def format_baseline(base: dict[str, Any], batch: IdentificationResult) -> str:
    """Lines printing the online identifier's estimates beside the batch ones."""
    if "error" in base:
        return f"004 online identifier: not run ({base['error']})"
    lines = [f"{base['method']} on the same log ({base['wall_s']:.1f} s)"
             + (f", DIVERGED at t = {base['diverged_at']:.3g} s" if base.get("diverged_at") is not None else "")
             + ":",
             f"{'parameter':<10} {'online':>13} {'batch':>13} {'online/batch-1':>15}"]
    for k, v in base["estimates"].items():
        b = batch.value(k) if k in batch.names else math.nan
        rel = base.get("relative_to_batch", {}).get(k, math.nan)
        tag = "" if k in batch.free else " (batch: fixed)"
        lines.append(f"{k:<10} {v:>13.6g} {b:>13.6g} {rel:>+15.3g}{tag}")
    e = base["observer_rmse"]
    lines.append("online identifier estimation errors (last quarter, RMS): "
                 + ", ".join(f"{k} {v:.3g}" for k, v in e.items()))
    return "\n".join(lines)
