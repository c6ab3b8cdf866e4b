"""Gradient-based search of the gains (in progress)."""
from __future__ import annotations

from typing import Any

__all__ = ["gradient_obstacles"]


def gradient_obstacles(prep: Any) -> list[str]:
    """Why the gradient method cannot run on this loop (empty: it can)."""
    out = []
    run = prep.run
    if run.plant.delays or run.controller.delays or run.plant.input_delays:
        out.append("the loop has delays")
    if any(t.kind == "peak" for t in prep.spec.terms):
        out.append("the objective has a peak term (a maximum over time)")
    if prep.samples.n > 1 and prep.spec.risk == "worst":
        out.append("the risk measure is the worst sample (a maximum over samples)")
    out.append("the gradient method is not built yet")
    return out
