"""Read a design file for ``idkit tune``: the design, its run, the ``[tune]`` table, the samples.

The design is read exactly as ``idkit certify`` / ``simulate`` read it (``--set`` overrides,
``--params`` applied the same way); the ``[tune]`` table is taken out before the scenario
validates the rest.  Every candidate is the same design data with the candidate's gains
written in (:func:`idkit.tuning.binding.with_gains`), so the scenario's own validation,
certification problem and runs apply to it unchanged.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from idkit.errors import DesignError
from idkit.tuning.binding import run_gains, with_gains
from idkit.tuning.samples import ParameterSamples, parameter_samples
from idkit.tuning.spec import TuneSpec, parse_tune

__all__ = ["Prepared", "prepare", "OPTION_KEYS"]

#: ``tune()`` keyword options that override the ``[tune]`` table.
OPTION_KEYS = ("method", "seed", "budget", "robustness", "risk", "max_evaluations")


@dataclass
class Prepared:
    """A design ready to tune.

    Attributes
    ----------
    file : str
        The design file.
    data : dict
        Its data (overrides applied, paths absolute, ``[tune]`` removed).
    scenario, design : module, object
        The scenario module and the validated design at the start gains.
    run : Run
        The design's first run at the nominal (identified) parameters.
    report : IdentificationReport or None
        The identification result used (``--params`` or the design's ``plant.params``).
    identified : dict or None
        ``--params`` 95 % intervals that change the certification problem, passed to it as
        ``idkit certify --params`` does.
    spec : TuneSpec
        The validated ``[tune]`` table.
    samples : ParameterSamples
        The parameter samples.
    all_gains : dict
        Every gain of the run at the start.
    params : str or None
        ``--params``.
    """

    file: str
    data: dict[str, Any]
    scenario: Any
    design: Any
    run: Any
    report: Any
    identified: Mapping[str, tuple[float, float]] | None
    spec: TuneSpec
    samples: ParameterSamples
    all_gains: dict[str, float]
    params: str | None
    start_values: dict[str, float] | None = None
    start_info: dict[str, Any] | None = None

    @property
    def start(self) -> np.ndarray:
        """Where the search starts: the design's own values of the free gains, or the LMI gain (``start = "lmi"``)."""
        src = self.start_values or self.all_gains
        return np.array([src[n] for n in self.spec.names], float)

    def design_with(self, values: Mapping[str, float]) -> tuple[dict[str, Any], Any, Any]:
        """``(data, scenario, design)`` with ``values`` written into the design (validated by the scenario).

        Parameters
        ----------
        values : mapping
            Gain name -> value.
        """
        from idkit.scenario import design_from_data

        data = with_gains(self.data, values, self.all_gains, self.file)
        mod, design = design_from_data(data, self.file)
        return data, mod, design

    def run_of(self, mod: Any, design: Any) -> Any:
        """The first run of a design at the nominal (identified) parameters.

        Parameters
        ----------
        mod : module
            The scenario module.
        design : object
            The validated design.
        """
        from idkit.identified import identified_runs

        return identified_runs(mod, list(mod.runs(design))[:1], self.params)[0]

    def problem(self, values: Mapping[str, float]) -> Any:
        """The scenario's certification problem of the design with ``values``.

        Parameters
        ----------
        values : mapping
            Gain name -> value.
        """
        _, mod, design = self.design_with(values)
        return mod.certification(design, self.identified)


def _signals(run: Any) -> dict[str, list[str]]:
    plant, ctrl = run.plant, run.controller
    peak = list(plant.input_names) + list(plant.state_names) + list(ctrl.state_names) + list(plant.signals) \
        + list(ctrl.signals)
    return {"errors": list(run.errors), "inputs": list(plant.input_names), "peak": list(dict.fromkeys(peak))}


def _report(mod: Any, data: Mapping[str, Any], params: str | None) -> Any:
    from idkit.results import load_result

    if params:
        return load_result(params)
    key = getattr(mod, "PARAMS_KEY", None)
    if key:
        table, name = key.split(".", 1)
        path = (data.get(table) or {}).get(name)
        if isinstance(path, str) and path:
            return load_result(path)
    return None


def _check_bounds(prep: Prepared) -> None:
    """Every bound must be a valid value of the design (its own validation), one gain at a time."""
    for g in prep.spec.gains:
        for side, v in (("lower", g.lower), ("upper", g.upper)):
            try:
                prep.design_with({g.name: v})
            except DesignError as exc:
                raise DesignError(f"the {side} bound {v:g} is outside the design's domain ({exc})", file=prep.file,
                                  key=f"tune.gains.{g.name}") from None


def prepare(path: str, *, params: str | None = None, overrides: Sequence[str] = (),
            options: Mapping[str, Any] | None = None, allow_rejected: bool = False) -> Prepared:
    """Read, validate and set up a design file for tuning.

    Parameters
    ----------
    path : str
        The design file with a ``[tune]`` table.
    params : str, optional
        Identification result (``--params``).
    overrides : sequence of str
        ``table.key=value`` items (``tune.*`` included).
    options : mapping, optional
        Values of :data:`OPTION_KEYS` that override the ``[tune]`` table (None entries ignored).
    allow_rejected : bool
        Use a result identification rejected.

    Raises
    ------
    DesignError
        A bad design or ``[tune]`` table (exit 2).
    """
    from idkit.identified import design_sets
    from idkit.design import apply_overrides, read_toml
    from idkit.scenario import design_from_data, resolve_design_paths

    path = str(path)
    if params is not None:
        from idkit.results import check_result_file

        check_result_file(params, allow_rejected)
    raw = apply_overrides(read_toml(path), design_sets(path, overrides, params, allow_rejected), file=path)
    table = dict(raw.get("tune") or {}) if isinstance(raw.get("tune"), Mapping) else raw.get("tune")
    if isinstance(table, dict):
        table.update({k: v for k, v in (options or {}).items() if v is not None and k in OPTION_KEYS})
    data = resolve_design_paths({k: v for k, v in raw.items() if k != "tune"}, path)
    mod, design = design_from_data(data, path)
    if not hasattr(mod, "certification"):
        raise DesignError(f"scenario {mod.NAME!r} declares no conditions: tune certifies its result", file=path,
                          key="scenario")
    from idkit.certification.fromdesign import load_identified

    from idkit.certification.fromdesign import effective_identified

    identified = effective_identified(mod, design, load_identified(params)) if params else None
    report = _report(mod, data, params)
    from idkit.identified import identified_runs

    run = identified_runs(mod, list(mod.runs(design))[:1], params)[0]
    spec = parse_tune(table, file=path, gain_names=list(run.controller.gains.names), signals=_signals(run),
                      parameter_names=list(run.plant.parameters.names))
    samples = parameter_samples(run, spec.robustness, spec.samples, spec.seed,
                                report if not spec.uncertainty else None, spec.uncertainty)
    prep = Prepared(path, data, mod, design, run, report, identified, spec, samples, run_gains(run), params)
    _check_bounds(prep)
    if spec.start == "lmi":
        prep.start_values, prep.start_info = _lmi_start(prep)
    return prep


def _lmi_start(prep: Prepared) -> tuple[dict[str, float], dict[str, Any]]:
    """The LMI state feedback of :func:`idkit.tuning.synthesis.lmi_state_feedback` as the start."""
    from idkit.tuning.synthesis import lmi_state_feedback

    setup = getattr(prep.scenario, "setup", None)
    s = setup(prep.design) if callable(setup) else None
    if s is None or getattr(s, "design_A", None) is None:
        raise DesignError("start = \"lmi\" needs a generic state-feedback or LQR design", file=prep.file,
                          key="tune.start")
    names = list(prep.run.controller.gains.names)
    missing = [n for n in names if n not in prep.spec.names]
    if missing:
        raise DesignError(f"start = \"lmi\" sets the whole gain: make {missing[0]} free too", file=prep.file,
                          key="tune.gains")
    K, info = lmi_state_feedback(s.design_A, s.design_B, prep.spec.lmi_decay)
    nx = s.design_A.shape[0] - (1 if any(n.startswith("Kz_") for n in names) else 0)
    vals = {}
    for i in range(K.shape[0]):
        vals.update({f"K_{i}_{j}": float(K[i, j]) for j in range(nx)})
        if f"Kz_{i}" in names:
            vals[f"Kz_{i}"] = float(K[i, nx])
    out = [n for n in names if not any(g.name == n and g.lower <= vals[n] <= g.upper for g in prep.spec.gains)]
    info["outside_bounds"] = out  # the search clips these into the bounds
    info["gains"] = vals
    return vals, info

