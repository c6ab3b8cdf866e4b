"""The output folder of ``idkit tune``, written atomically (staged beside it, then renamed).

* ``gains.toml``: the tables of the design that changed (paste them into the design file);
* ``design.toml``: the whole tuned design (absolute paths), the design ``cert.json`` was made from:
  ``idkit simulate DIR/design.toml --gains DIR/cert.json`` and ``idkit montecarlo`` accept the pair;
* ``cert.json``: the certificate of the tuned design (``idkit verify DIR/cert.json``);
* ``summary.json``: :meth:`idkit.tuning.result.TuneResult.to_dict`;
* ``responses.png``, ``convergence.png``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["write_outputs", "design_toml"]


def design_toml(data: dict[str, Any], tune_table: Any = None) -> str:
    """TOML text of design data (tomlkit; ``None`` values left out, as TOML has none).

    Parameters
    ----------
    data : dict
        Design data.
    tune_table : mapping, optional
        A ``[tune]`` table to append.
    """
    import tomlkit

    def clean(x: Any) -> Any:
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items() if v is not None}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x

    body = clean(dict(data))
    if tune_table is not None:
        body["tune"] = clean(tune_table)
    return tomlkit.dumps(body)


def write_outputs(result: Any, out: str | Path, *, force: bool = False, plots: bool = True) -> Path:
    """Write ``result``'s folder (see the module docstring); returns its path.

    Parameters
    ----------
    result : TuneResult
        What to write.
    out : path
        The folder (staged beside it and renamed into place).
    force : bool
        Replace an existing non-empty folder.
    plots : bool
        Write the PNG plots.
    """
    from idkit.jsonio import staged_directory, write_json_atomic, write_text_atomic

    prep = result.prep
    inputs = [prep.file, prep.params]
    with staged_directory(out, ".idkit-tune-", force=force, inputs=inputs) as tmp:
        write_text_atomic(tmp / "gains.toml", result.gains_toml)
        write_text_atomic(tmp / "design.toml", design_toml(result.tuned_data))
        write_json_atomic(tmp / "cert.json", result.cert)
        write_json_atomic(tmp / "summary.json", result.to_dict(), indent=2)
        if plots:
            from idkit.tuning.plots import plot_convergence, plot_responses

            plot_responses(result).savefig(tmp / "responses.png", dpi=110)
            plot_convergence(result).savefig(tmp / "convergence.png", dpi=110)
    return Path(out)
