"""The result of an experiment design: the designed input, its baselines, and the files written.

:class:`ExperimentDesign` holds the designed input and the baselines as
:class:`Candidate` objects, each re-derived from a fresh simulation and
information matrix; ``improvement`` is the ratio of the geometric means of
the free parameters' predicted standard deviations (baseline / designed).
"""
from __future__ import annotations

import html
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Candidate", "ExperimentDesign"]


@dataclass
class Candidate:
    """One input with everything predicted about it.

    Attributes
    ----------
    name : str
        ``designed``, ``random-phase multisine`` or ``PRBS``.
    u : ndarray (N,)
        Input samples.
    hold : str
        Reconstruction the identification will use.
    substeps : int
        RK4 substeps identification will choose for it.
    criterion : float
        Criterion value (averaged over the parameter points of a robust design).
    sd_scaled, sd : ndarray
        Predicted standard deviations of the free parameters (scaled; physical units).
    lambda_min : float
        Smallest eigenvalue of the parameters' information (scaled units).
    states : ndarray (N, nx)
        Predicted states at the nominal parameters.
    margins : dict
        Distance to each limit (negative: violated).
    """

    name: str
    u: np.ndarray
    hold: str
    substeps: int
    criterion: float
    sd_scaled: np.ndarray
    sd: np.ndarray
    lambda_min: float
    states: np.ndarray
    margins: dict[str, float]

    def geometric_mean_relative_sd(self, values: np.ndarray) -> float:
        """Geometric mean of ``sd / |value|`` over the free parameters (``nan`` when a value is 0)."""
        v = np.abs(np.asarray(values, float))
        if not np.all(v > 0):
            return math.nan
        r = np.asarray(self.sd) / v
        return float(np.exp(np.mean(np.log(r)))) if np.all(np.isfinite(r)) and np.all(r > 0) else math.inf


@dataclass
class ExperimentDesign:
    """A designed experiment (``idkit design-experiment``).

    Attributes
    ----------
    request : DesignRequest
        The checked request.
    design : Candidate
        The designed input.
    baselines : list of Candidate
        Random-phase multisine and PRBS of the same limits.
    solver : dict
        IPOPT's status and iterations (not trusted; every number is re-derived).
    identifiability : dict
        Analysis of the information summed over several admissible inputs.
    baseline_scale : dict
        Factor applied to each baseline's amplitude to meet the state limits.
    """

    request: Any
    design: Candidate
    baselines: list[Candidate]
    solver: dict[str, Any]
    identifiability: dict[str, Any] = field(default_factory=dict)
    baseline_scale: dict[str, float] = field(default_factory=dict)

    @property
    def values(self) -> np.ndarray:
        """Nominal values of the free parameters."""
        m, p = self.request.model, self.request.p
        return np.array([p[m.parameters.index(n)] for n in self.request.free])

    @property
    def improvement(self) -> dict[str, float]:
        """``{baseline: geometric-mean sd of the baseline / that of the design}``."""
        return {b.name: _geomean_ratio(b.sd, self.design.sd) for b in self.baselines}

    @property
    def feasible(self) -> bool:
        """Every limit holds at every sample of the designed experiment."""
        return all(v >= 0 for v in self.design.margins.values())

    @property
    def improved(self) -> bool:
        """A better value of the chosen criterion than every baseline, and every limit met.

        (The geometric-mean sd ratio, :attr:`improvement`, is reported beside it: an A- or
        E-optimal design may trade it for the criterion it was asked to minimise.)
        """
        return self.feasible and all(self.design.criterion < b.criterion for b in self.baselines)

    def to_json(self) -> dict[str, Any]:
        """The ``design.json`` dictionary."""
        req = self.request

        def cand(c: Candidate) -> dict[str, Any]:
            return {"criterion": c.criterion, "lambda_min": c.lambda_min, "hold": c.hold, "substeps": c.substeps,
                    "predicted_sd": {n: _num(s) for n, s in zip(req.free, c.sd)},
                    "predicted_relative_sd": {n: _num(s / abs(v)) if v != 0 else None
                                              for n, s, v in zip(req.free, c.sd, self.values)},
                    "geometric_mean_relative_sd": _num(c.geometric_mean_relative_sd(self.values)),
                    "constraint_margins": c.margins}

        return {
            "model": req.model.name, "criterion": req.kind, "basis": req.basis_name, "free": list(req.free),
            "fixed": {k: float(v) for k, v in req.fixed.items()},
            "parameter_values": {n: float(v) for n, v in zip(req.free, self.values)},
            "noise_std": {n: float(s) for n, s in zip(req.outputs, req.sigma)},
            "duration": req.duration, "dt": req.dt, "samples": int(req.time.size), "band_hz": list(req.band),
            "limits": {"u_min": req.limits.u_min, "u_max": req.limits.u_max, "rate_max": req.limits.rate_max,
                       "states": {s.state: [s.lower, s.upper] for s in req.state_limits}},
            "robust_samples": req.robust, "seed": req.seed,
            "designed": cand(self.design),
            "baselines": {b.name: {**cand(b), "amplitude_scale": self.baseline_scale.get(b.name, 1.0)}
                          for b in self.baselines},
            "predicted_improvement": {k: _num(v) for k, v in self.improvement.items()},
            "improved": self.improved, "feasible": self.feasible,
            "solver": self.solver, "identifiability": _jsonable_ident(self.identifiability),
        }

    def summary(self) -> str:
        """A few lines: criterion, improvement, predicted sd per parameter against the baselines."""
        req = self.request
        lines = [f"design-experiment {req.model.name}: {req.kind}-optimal {req.basis_name}, {req.duration:g} s at "
                 f"{req.dt:g} s, u in [{req.limits.u_min:g}, {req.limits.u_max:g}]"
                 + (f", |du/dt| <= {req.limits.rate_max:g}" if req.limits.rate_max else "")]
        lines.append("improvement of the geometric-mean sd: " + ", ".join(
            f"{k} {v:.3g}x" for k, v in self.improvement.items()) + ("" if self.improved else "  (NOT improved)"))
        head = f"{'parameter':<10} {'value':>11} {'sd designed':>12}" + "".join(f" {b.name[:14]:>15}" for b in self.baselines)
        lines.append(head)
        for i, n in enumerate(req.free):
            lines.append(f"{n:<10} {self.values[i]:>11.4g} {self.design.sd[i]:>12.3g}"
                         + "".join(f" {b.sd[i]:>15.3g}" for b in self.baselines))
        for k, v in self.design.margins.items():
            lines.append(f"margin {k}: {v:.4g}")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.summary()

    def to_pandas(self) -> Any:
        """DataFrame indexed by parameter: value and predicted sd of the design and each baseline."""
        import pandas as pd

        cols = {"value": self.values, "sd_designed": self.design.sd}
        for b in self.baselines:
            cols[f"sd_{b.name}"] = b.sd
        return pd.DataFrame(cols, index=pd.Index(self.request.free, name="parameter"))

    def input_frame(self) -> Any:
        """DataFrame ``t, u`` of the designed input."""
        import pandas as pd

        return pd.DataFrame({"t": self.request.time, "u": self.design.u})

    def plot(self) -> Any:
        """Input, predicted states (with their limits) and predicted relative sd against the baselines (one Figure)."""
        from matplotlib.figure import Figure

        from idkit.reporting.units import label, model_units

        req = self.request
        names = req.model.state_names
        units = model_units(req.model)
        rows = 2 + len(names)
        fig = Figure(figsize=(8, 1.9 * rows))
        ax = fig.add_subplot(rows, 1, 1)
        ax.plot(req.time, self.design.u, lw=0.7, label="designed")
        ax.plot(req.time, self.baselines[0].u, lw=0.5, alpha=0.6, label=self.baselines[0].name)
        for v in (req.limits.u_min, req.limits.u_max):
            ax.axhline(v, color="k", ls="--", lw=0.7)
        ax.set_ylabel(label(req.model.input_names[0], units.get(req.model.input_names[0])))
        ax.legend(fontsize=7, loc="upper right")
        limits = {lim.index: lim for lim in req.state_limits}
        for j, name in enumerate(names):
            a = fig.add_subplot(rows, 1, 2 + j)
            a.plot(req.time, self.design.states[:, j], lw=0.7, label="designed (predicted)")
            if j in limits:
                a.axhline(limits[j].lower, color="r", ls="--", lw=0.7)
                a.axhline(limits[j].upper, color="r", ls="--", lw=0.7, label="limit")
            a.set_ylabel(label(name, units.get(name)))
            a.legend(fontsize=7, loc="upper right")
        a.set_xlabel("t [s]")
        a = fig.add_subplot(rows, 1, rows)
        x = np.arange(len(req.free))
        w = 0.8 / (1 + len(self.baselines))
        typical = np.array([req.model.parameters[n].typical for n in req.free])
        ref = np.where(self.values != 0, np.abs(self.values), typical)  # a value of 0: relative to its typical size
        for k, c in enumerate([self.design] + self.baselines):
            a.bar(x + k * w, np.asarray(c.sd) / ref, w, label=c.name)
        a.set_yscale("log")
        a.set_xticks(x + w, req.free)
        a.set_ylabel("predicted sd / |value|" if np.all(self.values != 0) else "predicted sd / |value| (or typical)")
        a.legend(fontsize=7)
        fig.axes[0].set_title(f"{req.model.name}: {req.kind}-optimal input")
        fig.tight_layout()
        return fig

    def __repr__(self) -> str:
        from idkit.reporting.display import short_repr

        req = self.request
        return short_repr("ExperimentDesign", [req.model.name, f"{req.kind}-optimal",
                                               f"{len(req.time)} samples",
                                               "improved" if self.improved else "not improved",
                                               ", ".join(f"{k} {v:.3g}x" for k, v in self.improvement.items())])

    def _repr_html_(self) -> str:
        df = self.to_pandas()
        head = html.escape(self.summary().splitlines()[0]) + "<br>" + html.escape(self.summary().splitlines()[1])
        return f"<p>{head}</p>" + df.to_html(float_format=lambda v: f"{v:.4g}")

    def refusal(self) -> str | None:
        """Why this design must not be written as optimal (None when it improves on every baseline)."""
        if self.improved:
            return None
        why = []
        if not self.feasible:
            why.append("limits violated: " + ", ".join(f"{k} {v:.3g}" for k, v in self.design.margins.items() if v < 0))
        for b in self.baselines:
            if not self.design.criterion < b.criterion:
                why.append(f"no better than the {b.name} ({self.request.kind} criterion {self.design.criterion:.4g} "
                           f"vs {b.criterion:.4g}, geometric-mean sd ratio {self.improvement[b.name]:.3g})")
        return "the designed input does not improve on the baselines: " + "; ".join(why)

    def write_folder(self, out: str | Path, *, force: bool = False) -> list[str]:
        """Write the files into the folder ``out`` atomically; refuse a design that does not improve.

        Raises
        ------
        SolverError
            :meth:`refusal` is not None (nothing is written).
        """
        from idkit.errors import SolverError
        from idkit.jsonio import staged_directory

        why = self.refusal()
        if why is not None:
            raise SolverError(why + "; nothing written")
        with staged_directory(out, ".idkit-design-", force=force) as tmp:
            return self.write(tmp)

    def write(self, folder: str | Path) -> list[str]:
        """Write ``input.csv``, ``design.json`` and the plots into ``folder`` (an existing staging folder)."""
        from idkit.jsonio import to_jsonable, write_json_atomic

        folder = Path(folder)
        df = self.input_frame()
        df.to_csv(folder / "input.csv", index=False, float_format="%.10g")
        write_json_atomic(folder / "design.json", to_jsonable(self.to_json()), indent=2)
        fig = self.plot()
        fig.savefig(folder / "design.png", dpi=110)
        return ["input.csv", "design.json", "design.png"]


def _geomean_ratio(a: np.ndarray, b: np.ndarray) -> float:
    """Geometric mean of ``a / b`` (``inf`` or 0 when an sd is infinite, ``nan`` when both are)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return float(np.exp(np.mean(np.log(a / b))))


def _num(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _jsonable_ident(d: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in d.items() if k in ("singular_values", "condition_number", "unidentifiable",
                                                "directions", "kinds")}
