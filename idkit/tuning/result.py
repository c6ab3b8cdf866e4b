"""The typed result of ``idkit tune``: tuned gains, certificate, re-simulated figures, plots, files.

:class:`TuneResult` has ``summary()`` (text), ``to_pandas()`` (a table of every objective term,
constraint margin and condition margin, design vs tuned, nominal and worst sample), ``plot()``
(responses tuned vs design at the nominal parameters and at the tuned design's worst sample, and
the convergence history) and ``_repr_html_``; :meth:`TuneResult.write` writes the output folder
atomically (``gains.toml``, ``design.toml``, ``cert.json``, ``summary.json``, ``responses.png``,
``convergence.png``).
"""
from __future__ import annotations

import html
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

__all__ = ["TuneResult"]


def _fmt(x: Any) -> str:
    return "-" if x is None else (f"{x:.6g}" if isinstance(x, (int, float)) else str(x))


@dataclass
class TuneResult:
    """What ``idkit tune`` found, with every reported number from a fresh re-simulation.

    Attributes
    ----------
    status : str
        The optimiser's stop: ``converged``, ``max_evaluations`` or ``budget``.
    method, method_reason : str
        The optimiser and why it was chosen.
    tuned, start : dict
        :func:`idkit.tuning.measure.measure` of the tuned design and of the design's own gains.
    cert : dict
        The certificate of the tuned design (``cert.json``).
    verify_problems : list of str
        What re-verification of the certificate found (empty: it verifies).
    """

    prep: Any
    method: str
    method_reason: str
    status: str
    optimiser: dict[str, Any]
    record: Any
    tuned: dict[str, Any]
    start: dict[str, Any]
    cert: dict[str, Any]
    verify_problems: list[str]
    tuned_data: dict[str, Any]
    gains_toml: str
    tuned_run: Any
    simulations: int
    wall_s: float
    _sims: dict[str, Any] = field(default_factory=dict, repr=False)

    # -- verdicts ------------------------------------------------------------------------------------
    @property
    def gains(self) -> dict[str, float]:
        """The tuned values of the free gains."""
        return dict(self.tuned["gains"])

    @property
    def feasible(self) -> bool:
        """Every design constraint met at every sample and every condition above the safety margin (re-simulated)."""
        return bool(self.tuned["feasible"])

    @property
    def certified(self) -> bool:
        """The certificate's verdict is ``certified``, its gain box is verified and it re-verifies."""
        gs = self.cert.get("gain_set") or {}
        return self.cert.get("verdict") == "certified" and gs.get("verified") is True and not self.verify_problems

    @property
    def ok(self) -> bool:
        """Feasible, certified and the search finished within its budget (exit code 0)."""
        return self.feasible and self.certified and self.status != "budget"

    def verdict(self) -> str:
        """One line: what was shown."""
        if self.feasible and self.certified:
            head = "TUNED: certified gains that meet every constraint at every sample"
        elif self.feasible:
            head = f"NOT CERTIFIED: feasible gains, but the certificate is {self.cert.get('verdict')}"
            if self.verify_problems:
                head += f" and does not re-verify ({self.verify_problems[0]})"
        elif not self.tuned["integration"]["reliable"]:
            i = self.tuned["integration"]
            head = (f"NOT RELIABLE: the tuned figures change by {_fmt(i['max_relative_difference'])} (relative) at "
                    f"dt / 2 = {i['checked_dt']:g} s, more than {i['tolerance']:g}: refine simulation.dt")
        else:
            b = self.tuned["binding"]
            head = (f"INFEASIBLE within the bounds: best point violates {b['name']} "
                    f"(margin {_fmt(b['margin'])})")
        if self.status == "budget":
            head += "; search stopped by the budget"
        if not self.tuned.get("optimiser_consistent", True):
            head += (f"; NOTE: the optimiser saw objective {_fmt(self.tuned['optimiser_objective'])}, the tuned design "
                     f"file re-simulates to {_fmt(self.tuned['objective'])} (the design derives more than the free "
                     f"gains from them); the reported figures are the re-simulated ones")
        return head

    def to_dict(self) -> dict[str, Any]:
        """``summary.json``."""
        prep = self.prep
        return {
            "design": str(Path(prep.file).resolve()), "scenario": prep.scenario.NAME, "params": prep.params,
            "verdict": self.verdict(), "feasible": self.feasible, "certified": self.certified,
            "status": self.status, "method": self.method, "method_reason": self.method_reason,
            "optimiser": self.optimiser, "seed": prep.spec.seed, "budget_s": prep.spec.budget,
            "robustness": prep.spec.robustness + (f":{prep.spec.samples}" if prep.spec.samples else ""),
            "risk": prep.spec.risk + (f":{prep.spec.alpha:g}" if prep.spec.risk == "cvar" else ""),
            "samples": prep.samples.n, "samples_source": prep.samples.source, "safety": prep.spec.safety,
            "objective": [{"term": t.label, "weight": t.weight} for t in prep.spec.terms],
            "bounds": {g.name: [g.lower, g.upper] for g in prep.spec.gains},
            "start": {"from": prep.spec.start, **({"lmi": prep.start_info} if prep.start_info else {})},
            "tuned": self.tuned, "design_gains": self.start,
            "certificate": {"verdict": self.cert.get("verdict"),
                            "box": (self.cert.get("gain_set") or {}).get("box"),
                            "box_verified": (self.cert.get("gain_set") or {}).get("verified"),
                            "verify_problems": self.verify_problems},
            "evaluations": self.record.evaluations, "simulations": self.simulations, "wall_s": self.wall_s,
            "history": self.record.history,
            "note": "every figure above is from a fresh re-simulation of the design files (tuned: design.toml), "
                    "not from the optimiser's own evaluations",
        }

    def summary(self) -> str:
        """A plain-text report."""
        lines = [self.verdict(), f"method: {self.method_reason}; status {self.status}; "
                 f"{self.record.evaluations} candidates, {self.simulations} simulations, {self.wall_s:.1f} s",
                 f"samples: {self.prep.samples.source}"]
        lines.append("gains:  " + ", ".join(f"{n} {self.start['gains'][n]:.6g} -> {v:.6g}"
                                            for n, v in self.gains.items()))
        df = self.to_pandas()
        lines.append(df.to_string(float_format=lambda v: f"{v:.5g}"))
        box = (self.cert.get("gain_set") or {}).get("box")
        lines.append(f"certificate: {self.cert.get('verdict')}" + (
            "; box " + ", ".join(f"{k} [{a:.6g}, {b:.6g}]" for k, (a, b) in box.items()) if box else ""))
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.summary()

    def __repr__(self) -> str:
        from idkit.reporting.display import short_repr

        return short_repr("TuneResult", [Path(self.prep.file).name, self.verdict().split(":")[0], self.status,
                                         ", ".join(f"{n}={v:.4g}" for n, v in self.gains.items())])

    def to_pandas(self) -> Any:
        """Rows: objective, terms, constraint and condition margins; columns: design/tuned x nominal/worst."""
        import pandas as pd

        rows = []
        s, t = self.start, self.tuned
        rows.append(("objective", "", s["objective_nominal"], s["objective_worst"], t["objective_nominal"],
                     t["objective_worst"]))
        for k in t["terms"]:
            rows.append(("term", k, s["terms"][k]["nominal"], s["terms"][k]["worst"], t["terms"][k]["nominal"],
                         t["terms"][k]["worst"]))
        for k in t["constraints"]:
            sc = s["constraints"].get(k, {})
            rows.append(("constraint margin", k, sc.get("nominal"), sc.get("worst"), t["constraints"][k]["nominal"],
                         t["constraints"][k]["worst"]))
        for k in sorted(set(t["conditions"]) | set(s["conditions"])):
            rows.append(("condition margin", k, s["conditions"].get(k), None, t["conditions"].get(k), None))
        cols = ["kind", "name", "design_nominal", "design_worst", "tuned_nominal", "tuned_worst"]
        df = pd.DataFrame(rows, columns=cols).set_index(["kind", "name"])
        return df.apply(pd.to_numeric)

    def _repr_html_(self) -> str:
        return (f"<p><b>{html.escape(self.verdict())}</b><br>{html.escape(self.method_reason)}</p>"
                + self.to_pandas().to_html(float_format=lambda v: f"{v:.5g}", na_rep="-"))

    # -- plots ---------------------------------------------------------------------------------------
    def simulations_for_plots(self) -> dict[str, Any]:
        """Trajectories (simulated once, then kept): design and tuned at nominal and at the tuned worst sample."""
        if self._sims:
            return self._sims
        from idkit.simulation.runner import simulate_run
        from idkit.tuning.measure import worst_sample

        prep = self.prep
        run0 = prep.run_of(prep.scenario, prep.design)
        w = int(self.tuned["worst_sample"])
        pairs = {"design": run0, "tuned": self.tuned_run}
        for k, r in list(pairs.items()):
            self._sims[f"{k} nominal"] = (r, simulate_run(r))
            if w > 0:
                rw = worst_sample(r, prep.samples, w)
                self._sims[f"{k} sample {w}"] = (rw, simulate_run(rw))
        return self._sims

    def plot(self) -> Any:
        """Figure: responses tuned vs design (nominal and worst sample) and the convergence history."""
        from idkit.tuning.plots import plot_tune

        return plot_tune(self)

    def write(self, out: str | Path, *, force: bool = False, plots: bool = True) -> Path:
        """Write the output folder atomically (staged beside ``out``, then renamed).

        Parameters
        ----------
        out : path
            The folder.
        force : bool
            Replace an existing non-empty folder.
        plots : bool
            Write the PNG plots.
        """
        from idkit.tuning.output import write_outputs

        return write_outputs(self, out, force=force, plots=plots)

    @property
    def exit_code(self) -> int:
        """0 tuned and certified; 1 infeasible, not certified, or the budget ran out."""
        return 0 if self.ok else 1
