"""Where a controller gain lives in a design file, and the design with tuned gains.

``idkit tune`` searches over the controller's gains (the names of
:attr:`idkit.controller.Controller.gains`) and writes them back into the design
data, so that the tuned design is an ordinary design file: ``idkit certify``,
``simulate`` and ``verify`` rebuild everything from it.  A gain ``name`` is
``[gains] name`` (the paper scenarios; a missing entry is added there), ``[controller] name`` (the generic PID),
or an entry of ``[controller] gain`` (the generic state feedback: ``K_i_j`` is row
``i``, column ``j`` of ``K``, ``Kz_i`` the integral column).  An LQR design
becomes a state-feedback design with the tuned ``K`` (its ``q`` and ``r`` no
longer decide the gain).  :func:`check_roundtrip` rebuilds the tuned design and
checks that its run carries exactly the tuned gains.
"""
from __future__ import annotations

import copy
import re
from typing import Any, Mapping, Sequence

from idkit.errors import DesignError

__all__ = ["run_gains", "with_gains", "check_roundtrip", "gains_snippet"]

_K = re.compile(r"^K_(\d+)_(\d+)$")
_KZ = re.compile(r"^Kz_(\d+)$")


def run_gains(run: Any) -> dict[str, float]:
    """Every gain of ``run``'s controller as the run applies it (nominal, overridden by ``run.gains``).

    Parameters
    ----------
    run : Run
        A closed-loop run.
    """
    g = dict(zip(run.controller.gains.names, (float(v) for v in run.controller.gains.nominal)))
    g.update({k: float(v) for k, v in run.gains.items()})
    return g


def _state_feedback(ctrl: dict[str, Any], values: Mapping[str, float], all_gains: Mapping[str, float]) -> None:
    nx = sum(1 for n in all_gains if _K.match(n) and _K.match(n).group(1) == "0")
    nz = 1 if any(_KZ.match(n) for n in all_gains) else 0
    nu = sum(1 for n in all_gains if _K.match(n) and _K.match(n).group(2) == "0")
    merged = dict(all_gains)
    merged.update(values)
    flat = []
    for i in range(nu):
        flat += [float(merged[f"K_{i}_{j}"]) for j in range(nx)]
        if nz:
            flat.append(float(merged[f"Kz_{i}"]))
    ctrl["kind"] = "state_feedback"
    ctrl["gain"] = flat
    ctrl.pop("q", None)
    ctrl.pop("r", None)


def with_gains(data: Mapping[str, Any], values: Mapping[str, float], all_gains: Mapping[str, float],
               file: str | None = None) -> dict[str, Any]:
    """The design data with ``values`` written where each gain lives (a modified deep copy).

    Parameters
    ----------
    data : mapping
        Parsed design data (``scenario = ...`` and its tables).
    values : mapping
        Gain name -> new value.
    all_gains : mapping
        Every gain of the run as applied (:func:`run_gains`), for a state feedback written whole.
    file : str, optional
        The design file, named in errors.

    Raises
    ------
    DesignError
        A gain with no place in the design file (key ``tune.gains.<name>``).
    """
    out = copy.deepcopy(dict(data))
    sf = {}
    for name, v in values.items():
        for table in ("gains", "controller"):
            tab = out.get(table)
            if isinstance(tab, dict) and name in tab and not isinstance(tab[name], (dict, list)):
                tab[name] = float(v)
                break
        else:
            ctrl = out.get("controller")
            if (isinstance(ctrl, dict) and ctrl.get("kind") in ("lqr", "state_feedback")
                    and (_K.match(name) or _KZ.match(name))):
                sf[name] = float(v)
                continue
            if isinstance(out.setdefault("gains", {}), dict) and not isinstance(ctrl, dict):
                out["gains"][name] = float(v)  # a [gains] table left to its defaults (the scenario validates it)
                continue
            raise DesignError(f"gain {name!r} has no value in the design file's [gains] or [controller] tables",
                              file=file, key=f"tune.gains.{name}")
    if sf:
        _state_feedback(out["controller"], sf, all_gains)
    return out


def check_roundtrip(run: Any, values: Mapping[str, float], file: str | None = None) -> None:
    """Check that ``run`` (built from a tuned design) applies exactly ``values``.

    Parameters
    ----------
    run : Run
        The first run of the tuned design.
    values : mapping
        The tuned gains.
    file : str, optional
        The design file, named in the error.

    Raises
    ------
    DesignError
        A gain the design does not pass on to its controller unchanged.
    """
    got = run_gains(run)
    for name, v in values.items():
        if name not in got or not abs(got[name] - float(v)) <= 1e-12 * max(1.0, abs(float(v))):
            raise DesignError(f"the design does not apply gain {name!r} as written (set {float(v)!r}, the run has "
                              f"{got.get(name)!r}); it cannot be tuned through this design file", file=file,
                              key=f"tune.gains.{name}")


def gains_snippet(data: Mapping[str, Any], tuned: Mapping[str, Any], names: Sequence[str], header: str) -> str:
    """TOML text of the tables of ``tuned`` that differ from ``data`` (what to paste into the design file).

    Parameters
    ----------
    data, tuned : mapping
        The design data before and after :func:`with_gains`.
    names : sequence of str
        The tuned gains (named in the header comment).
    header : str
        A comment line put first (escaped: one line, no control characters).
    """
    import tomlkit

    doc = tomlkit.document()
    safe = "".join(ch if ch.isprintable() else "?" for ch in header)
    doc.add(tomlkit.comment(safe))
    doc.add(tomlkit.comment("tuned gains: " + ", ".join(names)))
    for table in ("gains", "controller"):
        a, b = data.get(table), tuned.get(table)
        if not isinstance(b, dict) or a == b:
            continue
        tab = tomlkit.table()
        for k, v in b.items():
            if not isinstance(a, dict) or a.get(k) != v:
                tab.add(k, v)
        for k in (a or {}):
            if k not in b:
                tab.add(tomlkit.comment(f"remove {k} (no longer used)"))
        doc.add(table, tab)
    return tomlkit.dumps(doc)
