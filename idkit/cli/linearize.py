"""``idkit linearize --model M [--option k=v ...] [--params result.json] [--at NAME=VALUE ...] [--out lin.json]``.

Writes the Jacobians ``A, B, C, D`` of the model at an operating point, with
the point, the names of the states, inputs and outputs and the parameter
values used, as JSON (stdout when no ``--out``).  ``--at`` gives states and
inputs by name; when it gives as many of them as the plant has inputs and
``--trim`` is set, ``f(x, u) = 0`` is solved for the rest
(:func:`idkit.controllers.library.trim`); otherwise unnamed states and inputs
are at the model's initial state and 0.  Delayed arguments are set to their
current values and input rates to 0 (:func:`idkit.model.linearize`).
"""
from __future__ import annotations

import argparse
import json
import math
import re
import sys
from typing import Any, Sequence

import numpy as np

from idkit.cli.main import OneLineParser
from idkit.errors import DesignError

__all__ = ["linearize_main", "linearization_document"]


class _Parser(OneLineParser):
    """One error line naming the command once, with a "did you mean" (:class:`~idkit.cli.main.OneLineParser`)."""


def _pairs(items: Sequence[str], what: str) -> dict[str, Any]:
    from idkit.design import parse_value

    out: dict[str, Any] = {}
    for it in items:
        if "=" not in it:
            raise DesignError(f"{it!r} is not NAME=VALUE", key=what)
        k, v = it.split("=", 1)
        out[k.strip()] = parse_value(v.strip())
    return out


_DECIMAL = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def _numbers(items: Sequence[str], what: str) -> dict[str, float]:
    """``NAME=VALUE`` items with plain decimal numbers (no ``1_0``, ``nan``, ``inf`` or hexadecimal)."""
    out: dict[str, float] = {}
    for it in items:
        if "=" not in it:
            raise DesignError(f"{it!r} is not NAME=VALUE", key=what)
        k, v = (x.strip() for x in it.split("=", 1))
        if not _DECIMAL.fullmatch(v) or not math.isfinite(float(v)):
            raise DesignError(f"{k}: expected a finite decimal number, got {v!r}", key=what)
        if k in out:
            raise DesignError(f"{k} given twice", key=what)
        out[k] = float(v)
    return out


def linearization_document(model: Any, values: dict[str, float], at: dict[str, float], *, trim: bool = False
                           ) -> dict[str, Any]:
    """The JSON document of a linearisation.

    Parameters
    ----------
    model : Model
        The plant.
    values : dict
        Parameter values (every parameter).
    at : dict
        Given states and inputs by name.
    trim : bool
        Solve ``f(x, u) = 0`` for the states and inputs not given.

    Returns
    -------
    dict
        ``model, states, inputs, outputs, x_op, u_op, parameters, A, B, C, D, xdot_op, trimmed``.

    Raises
    ------
    DesignError
        A name in ``at`` that is not a state or input, or a value that is not a finite number.
    """
    from idkit.controllers.library import trim as trim_point
    from idkit.model import linearize

    for k, v in at.items():
        if k not in model.state_names and k not in model.input_names:
            raise DesignError(f"{k!r} is not a state or input of {model.name} (states: "
                              f"{', '.join(model.state_names)}; inputs: {', '.join(model.input_names)})", key="--at")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            raise DesignError(f"{k}: expected a finite number, got {v!r}", key="--at")
    p = model.parameters.vector(values)
    if trim:
        from idkit.errors import SolverError

        try:
            x, u, _ = trim_point(model, p, {k: float(v) for k, v in at.items() if k in model.state_names},
                                 {k: float(v) for k, v in at.items() if k in model.input_names})
        except SolverError as exc:  # the --at values admit no equilibrium: bad input
            raise DesignError(str(exc), key="--at") from None
        except DesignError as exc:
            raise DesignError(str(exc).split(": ", 1)[-1], key="--at") from None
    else:
        x = np.array([float(at.get(n, s.initial)) for n, s in zip(model.state_names, model.states)])
        u = np.array([float(at.get(n, 0.0)) for n in model.input_names])
    A, B, C, D = linearize(model, x, u, p)
    m = model.without_delays()
    xdot = np.array(m.f(0.0, x, u, np.zeros(m.nu), p, np.zeros(0)), float).ravel()
    for key, arr in (("A", A), ("B", B), ("C", C), ("D", D), ("xdot_op", xdot)):  # no nulls in the JSON (issue 12)
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(np.asarray(arr, float))))
        if bad:
            where = ", ".join(f"{k}={float(v):g}" for k, v in at.items()) or "the model's initial state, inputs 0"
            raise DesignError(f"the linearisation at {where} is not finite ({bad} non-finite entr"
                              f"{'y' if bad == 1 else 'ies'} in {key}): choose an operating point where the model "
                              "is defined", key="--at")
    return {"model": model.name, "states": model.state_names, "inputs": model.input_names,
            "outputs": model.output_names, "x_op": x.tolist(), "u_op": u.tolist(),
            "parameters": {k: float(v) for k, v in model.parameters.as_dict(p).items()},
            "A": A.tolist(), "B": B.tolist(), "C": C.tolist(), "D": D.tolist(), "xdot_op": xdot.tolist(),
            "trimmed": bool(trim),
            "note": "delayed arguments at their current values, input rates 0; x' = A dx + B du, y = C dx + D du "
                    "about (x_op, u_op) (an equilibrium only when xdot_op = 0)"}


def linearize_main(argv: Sequence[str]) -> int:
    """``idkit linearize``: write A, B, C, D and the operating point as JSON."""
    from idkit.jsonio import to_jsonable, write_json_atomic
    from idkit.models import get_model
    from idkit.results import load_result

    ap = _Parser(prog="idkit linearize", formatter_class=argparse.RawDescriptionHelpFormatter,
                 description="Linearise a model at an operating point: A, B, C, D, the operating point and\n"
                             "xdot there, as JSON (on stdout unless --out).",
                 epilog="example:\n  idkit linearize --model ehs_pump --trim --at x1=0.01\n"
                        "  idkit linearize --model piezo_boucwen --params result.json --out lin.json")
    ap.add_argument("--model", required=True,
                    help="model name, plug-in name or plant file path/to/plant.py (required)")
    ap.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                    help="model build option, see 'idkit models'; repeatable (default: the build defaults)")
    ap.add_argument("--params", default=None, metavar="RESULT.JSON",
                    help="identification result.json, values mapped by name (default: nominal values)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE",
                    help="a parameter value, wins over --params (default: none)")
    ap.add_argument("--at", action="append", default=[], metavar="NAME=VALUE",
                    help="a state or input value (default: the declared initial state, inputs 0)")
    ap.add_argument("--allow-rejected", action="store_true",
                    help="use a --params result that identify rejected, recorded in the output (default: refused)")
    ap.add_argument("--trim", action="store_true",
                    help="solve f(x, u) = 0 for the states and inputs not given (default: off)")
    ap.add_argument("--out", default=None, metavar="FILE.json", help="JSON file (default: stdout)")
    a = ap.parse_args(list(argv))
    if a.out is not None:
        from idkit.jsonio import check_output_file

        check_output_file(a.out, inputs=[a.params, a.model.split(":")[0] if ".py" in a.model else None])  # first
    at = _numbers(a.at, "--at")
    sets = _numbers(a.sets, "--set")
    try:
        model = get_model(a.model, **_pairs(a.option, "--option"))
    except TypeError as exc:
        raise DesignError(f"bad build option for {a.model}: {exc}", key="--option") from None
    values = model.parameters.as_dict()
    rejected = None
    if a.params:
        rep = load_result(a.params, model)
        rep.check_accepted(a.allow_rejected)  # a result identify rejected: exit 2 unless --allow-rejected
        rejected = rep.rejection
        values.update(rep.values)
    for k, v in sets.items():
        if k not in model.parameters:
            raise DesignError(f"{k!r} is not a parameter of {model.name}", key="--set")
        values[k] = v
    doc = linearization_document(model, values, at, trim=a.trim)
    if rejected is not None:
        doc["identification_rejected"] = f"{a.params} {rejected} (used because of --allow-rejected)"
        print(f"WARNING: --allow-rejected: {a.params} {rejected}", file=sys.stderr)
    if a.out:
        try:
            write_json_atomic(a.out, to_jsonable(doc), indent=2)
        except OSError as exc:
            from idkit.errors import OutputError

            raise OutputError(f"cannot write: {exc.strerror or exc}", path=a.out) from None
        print(f"wrote {a.out}: A {len(doc['A'])}x{len(doc['A'][0]) if doc['A'] else 0}, "
              f"B {len(doc['B'])}x{len(doc['B'][0]) if doc['B'] else 0}")
    else:
        json.dump(to_jsonable(doc), sys.stdout, indent=2)
        print()
    return 0
