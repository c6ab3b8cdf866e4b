"""Prediction-error identification, K steps ahead: the log cut into segments, each with its own initial state.

For a marginally stable or unstable plant a simulation over the whole log
drifts from any small error, and the simulation-error cost is dominated by
that drift.  The K-step-ahead prediction error instead simulates only K
samples from a state known at the start of each window: the log is cut into
consecutive segments of ``K + 1`` samples (sharing their end samples), each a
"log" of its own with its own fitted initial state and no continuity
between them (multiple-shooting nodes without the continuity constraints),
and the shared parameters are fitted to all of them by the same estimator
(:func:`idkit.identification.estimator.identify`).  The covariance includes
the segments' initial states as nuisance variables, so the intervals account
for them.

Choices: a band-limited input reconstruction assumes a periodic record, which
a segment is not, so segments use ``foh`` instead (said in the hold reason);
the noise levels are estimated once on each whole log (short segments give
poor third-difference estimates) unless given; the unmeasured initial states
start at the model's defaults (no prefit per segment).
"""
from __future__ import annotations

from dataclasses import replace
from typing import Any, Sequence

import numpy as np

from idkit.errors import DataError
from idkit.identification.dataset import Dataset

__all__ = ["segment_datasets", "pooled_fit"]


def segment_datasets(datasets: Sequence[Dataset], horizon: int) -> list[Dataset]:
    """Cut each log into segments of ``horizon + 1`` samples (consecutive segments share an end sample).

    Parameters
    ----------
    datasets : sequence of Dataset
        The logs.
    horizon : int
        Prediction horizon ``K`` in samples (at least 2).

    Raises
    ------
    DataError
        A horizon below 2 or longer than a log.
    """
    if not (isinstance(horizon, (int, np.integer)) and horizon >= 2):
        raise DataError(f"--horizon {horizon}: must be an integer >= 2 (samples)")
    from idkit.identification.dataset import estimate_noise

    out = []
    for d in datasets:
        n = d.time.size
        hint = {k: estimate_noise(v) for k, v in d.outputs.items()}  # on the whole log
        if horizon + 1 > n:
            raise DataError(f"--horizon {horizon}: longer than the log ({n} samples)", file=d.path)
        starts = range(0, n - horizon, horizon)
        for a in starts:
            b = a + horizon + 1
            hold, why = d.hold, d.hold_reason
            if hold == "bandlimited":
                hold, why = "foh", "segments of a K-step-ahead fit are not periodic: foh instead of bandlimited"
            out.append(replace(d, path=f"{d.path}[{a + 1}:{b}]", time=d.time[a:b], inputs=d.inputs[a:b],
                               outputs={k: v[a:b] for k, v in d.outputs.items()}, hold=hold, hold_reason=why,
                               noise_hint=hint))
    return out


def pooled_fit(res: Any, horizon: int, n_logs: int) -> dict[str, Any]:
    """The K-step-ahead fit over all segments: RMSE per output pooled from the segments' RMSEs.

    Parameters
    ----------
    res : IdentificationResult
        The fit on the segments.
    horizon : int
        ``K``.
    n_logs : int
        Number of original logs.
    """
    per = res.fit.get("per_log") or []
    sq: dict[str, float] = {}
    cnt: dict[str, int] = {}
    for f, n in zip(per, res.info.get("samples_per_log", [])):
        for k, v in f["rmse"].items():
            sq[k] = sq.get(k, 0.0) + v**2 * n
            cnt[k] = cnt.get(k, 0) + n
    rmse = {k: float(np.sqrt(sq[k] / cnt[k])) for k in sq}
    return {"rmse": rmse, "kind": f"{horizon}-step-ahead prediction", "segments": len(per), "logs": n_logs}
