"""Identifiability: the SVD of the noise-weighted output sensitivities to the scaled free parameters.

After projecting out what the fitted initial states can explain, a singular
value below ``1e-7`` of the largest (structural) or below ``1`` (practical: a
1-sigma uncertainty of that combination larger than one scaled unit) flags
the combination named by the right singular vector.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from idkit.identification.lm import STRUCT_TOL as _STRUCT_TOL
from idkit.model import Model

__all__ = ["identifiability", "unidentifiable_message", "only_kind", "PRACTICAL_TOL"]

#: Singular value (in noise levels per scaled unit) below which a combination is practically unidentifiable.
PRACTICAL_TOL = 1.0
_PRACT_TOL = PRACTICAL_TOL


def identifiability(J: np.ndarray, names: Sequence[str], n_params: int) -> dict[str, Any]:
    """SVD identifiability analysis of a weighted sensitivity matrix.

    Parameters
    ----------
    J : ndarray (m, n)
        Noise-weighted sensitivities; the first ``n_params`` columns are the
        scaled free parameters, the rest nuisance (initial state), which are
        projected out first.
    names : sequence of str
        Names of the first ``n_params`` columns.
    n_params : int
        Number of parameter columns.

    Returns
    -------
    dict
        ``singular_values`` (descending), ``condition_number``,
        ``unidentifiable`` (list of name lists), ``directions`` (list of
        ``{name: component}``), ``kinds`` ("structural"/"practical").
    """
    Jp = J[:, :n_params]
    Jn = J[:, n_params:]
    if Jn.shape[1]:
        Q, _ = np.linalg.qr(Jn)
        Jp = Jp - Q @ (Q.T @ Jp)
    if n_params == 0:
        return {"singular_values": [], "condition_number": 1.0, "unidentifiable": [], "directions": [], "kinds": []}
    _, s, Vt = np.linalg.svd(Jp, full_matrices=False)
    smax = float(s[0]) if s.size else 0.0
    groups, dirs, kinds = [], [], []
    for i in range(s.size):
        structural = s[i] <= _STRUCT_TOL * smax or smax == 0.0
        practical = s[i] < _PRACT_TOL
        if not (structural or practical):
            continue
        v = Vt[i]
        v = v * np.sign(v[np.argmax(np.abs(v))])
        big = np.abs(v) >= 0.2 * np.max(np.abs(v))
        groups.append([names[j] for j in range(n_params) if big[j]])
        dirs.append({names[j]: float(round(v[j], 4)) for j in range(n_params) if big[j]})
        kinds.append("structural" if structural else "practical")
    cond = float(smax / s[-1]) if s[-1] > 0 else math.inf
    return {"singular_values": [float(x) for x in s], "condition_number": cond, "unidentifiable": groups,
            "directions": dirs, "kinds": kinds}


def unidentifiable_message(model: Model, ident: dict[str, Any], measured: Sequence[str], *,
                           at: str = "the start point") -> str:
    """One line naming each flagged combination, its kind, and a parameter to fix.

    Parameters
    ----------
    model : Model
        Plant.
    ident : dict
        :func:`identifiability` output.
    measured : sequence of str
        The measured outputs.
    at : str
        Where the check was made ("the start point", "the estimate").
    """
    parts = []
    for grp, d, kind in zip(ident["unidentifiable"], ident["directions"], ident["kinds"]):
        combo = " ".join(f"{c:+.2f}*{n}" for n, c in d.items())
        first = grp[0]
        nom = model.parameters[first].nominal
        parts.append(f"{', '.join(grp)} ({kind}: moving along [{combo}] in scaled units leaves the outputs "
                     f"{'unchanged' if kind == 'structural' else 'within the noise'}; fix one, e.g. --fix {first}={nom:g})")
    return (f"free parameters of {model.name} cannot be identified from the measured outputs "
            f"{', '.join(measured)} (checked at {at}): " + "; ".join(parts)
            + ", or measure another output; --allow-unidentifiable overrides")


def only_kind(ident: dict[str, Any], kind: str) -> dict[str, Any]:
    """``ident`` restricted to the flagged combinations of one kind ("structural" or "practical")."""
    keep = [i for i, k in enumerate(ident["kinds"]) if k == kind]
    out = dict(ident)
    for key in ("unidentifiable", "directions", "kinds"):
        out[key] = [ident[key][i] for i in keep]
    return out
