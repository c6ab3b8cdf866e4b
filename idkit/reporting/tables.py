"""Result tables for notebooks and reports, as pandas DataFrames."""
from __future__ import annotations

from typing import Any, Mapping

__all__ = ["conditions_table", "metrics_table"]


def conditions_table(cert: Mapping[str, Any]) -> Any:
    """The conditions of a certificate (``idkit.certification.certify.certify`` output) as a DataFrame.

    Columns: condition id, expression, margin at the design point, rigorous verdict.
    """
    import pandas as pd

    return pd.DataFrame([{"condition": c["id"], "expression": c["expression"], "margin": c["value"],
                          "holds (rigorous)": c["holds"]} for c in cert["conditions"]])


def metrics_table(results: Mapping[str, Any]) -> Any:
    """Tracking RMSE, max error after the transient and violated constraints of several runs.

    ``results`` maps a run label to a :class:`~idkit.simulation.runner.SimulationResult`.
    """
    import pandas as pd

    rows = []
    for label, res in results.items():
        m = res.metrics
        row: dict[str, Any] = {"run": label}
        row.update({f"rmse {k}": v for k, v in m["tracking_rmse"].items()})
        row.update({f"max after transient {k}": v for k, v in m["tracking_max_after_transient"].items()})
        row["violated"] = ", ".join(c["name"] for c in m["constraints"] if c["violated"]) or "none"
        row["finite"] = m["finite"]
        row["reliable"] = m.get("integration_reliable", True)
        rows.append(row)
    return pd.DataFrame(rows).set_index("run")
