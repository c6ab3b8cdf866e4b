"""Result tables for notebooks and reports, as pandas DataFrames, with units in the column names or a unit column."""
from __future__ import annotations

from typing import Any, Mapping

from idkit.reporting.units import label, metric_units

__all__ = ["conditions_table", "metrics_table", "parameters_table", "box_table"]


def conditions_table(cert: Mapping[str, Any]) -> Any:
    """The conditions of a certificate (``idkit.certification.certify.certify`` output) as a DataFrame.

    Columns: condition id, expression, margin at the design point (positive
    when the condition holds, in the unit of the condition's own expression),
    rigorous verdict (proved in ball arithmetic: True, refuted: False,
    undecided: None).
    """
    import pandas as pd

    return pd.DataFrame([{"condition": c["id"], "expression": c["expression"], "margin": c["value"],
                          "holds (rigorous)": c["holds"]} for c in cert["conditions"]])


def box_table(cert: Mapping[str, Any], units: Mapping[str, str] | None = None) -> Any:
    """The certified gain box of a certificate: gain, unit, lower, upper, design value (when recorded).

    Parameters
    ----------
    cert : mapping
        A certificate.
    units : mapping, optional
        ``gain -> unit`` (e.g. :func:`idkit.reporting.units.model_units` of the controller).
    """
    import pandas as pd

    box = (cert.get("gain_set") or {}).get("box") or {}
    point = cert.get("point") or {}
    rows = [{"gain": g, "unit": (units or {}).get(g, ""), "lower": lo, "upper": hi, "design": point.get(g)}
            for g, (lo, hi) in box.items()]
    return pd.DataFrame(rows, columns=["gain", "unit", "lower", "upper", "design"]).set_index("gain")


def metrics_table(results: Mapping[str, Any], runs: Mapping[str, Any] | None = None) -> Any:
    """Tracking RMSE, max error after the transient, control energy and violated constraints of several runs.

    Parameters
    ----------
    results : mapping
        Run label -> :class:`~idkit.simulation.runner.SimulationResult`.
    runs : mapping, optional
        Run label -> :class:`~idkit.scenario.Run`: the units of the errors and
        inputs go into the column names (``rmse e [m]``).

    Returns
    -------
    pandas.DataFrame
        One row per run.
    """
    import pandas as pd

    rows = []
    for lab, res in results.items():
        m = res.metrics
        mu = metric_units(runs[lab], m) if runs and lab in runs else {}
        row: dict[str, Any] = {"run": lab}
        row.update({label(f"rmse {k}", mu.get("tracking_rmse", {}).get(k)): v for k, v in m["tracking_rmse"].items()})
        row.update({label(f"max after {m.get('transient_s', 0):g} s transient {k}",
                          mu.get("tracking_max_after_transient", {}).get(k)): v
                    for k, v in m["tracking_max_after_transient"].items()})
        row.update({label(f"energy {k}", mu.get("control_energy", {}).get(k)): v
                    for k, v in m.get("control_energy", {}).items()})
        row["violated"] = ", ".join(c["name"] for c in m["constraints"] if c["violated"]) or "none"
        row["finite"] = m["finite"]
        row["reliable"] = m.get("integration_reliable", True)
        rows.append(row)
    return pd.DataFrame(rows).set_index("run")


def parameters_table(identification: Mapping[str, Any], model: Any = None) -> Any:
    """Estimates of an identification (``result.json`` content) with units and 95 % intervals.

    Parameters
    ----------
    identification : mapping
        The result.
    model : Model, optional
        The plant, for the units (default: a ``unit`` stored beside each entry).

    Returns
    -------
    pandas.DataFrame
        Indexed by parameter: unit, estimate, std, 95 % low/high, +- % of the estimate, fixed.
    """
    import pandas as pd

    units = {p.name: p.unit for p in model.parameters} if model is not None else {}
    rows = []
    for n, e in identification["parameters"].items():
        ci = e.get("ci95") or [None, None]
        v = e["value"]
        rel = (100 * max(v - ci[0], ci[1] - v) / abs(v)) if ci[0] is not None and v else None
        rows.append({"parameter": n, "unit": units.get(n, e.get("unit", "")), "estimate": v, "std": e.get("std"),
                     "95 % low": ci[0], "95 % high": ci[1], "+- % of estimate": rel, "fixed": e.get("fixed", False)})
    return pd.DataFrame(rows).set_index("parameter")

