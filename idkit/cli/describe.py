"""``idkit models`` and ``idkit describe MODEL [--option key=value ...] [--tsv FILE]``.

``models`` lists the declared plants; ``describe`` prints one model's states,
inputs, outputs, delays and its parameter table (id, nominal, bounds, unit,
scale), with the table's validation findings, and can write the table as TSV
(PEtab-like columns).
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

from idkit.cli.main import OneLineParser
from idkit.errors import DesignError

__all__ = ["models_main", "describe_main", "parameter_rows", "build_options", "option_hint"]


def build_options(name: str) -> list[tuple[str, str]]:
    """Build options of a built-in model: ``(name, default)`` pairs read from its ``build()`` signature.

    Keyword parameters with a default are listed (``repr`` of the default,
    with its ``Literal`` choices when annotated so); ``**kwargs`` is shown as
    ``**name`` with an empty default.  A name that is not a built-in model
    (a plant file or plug-in) gives an empty list.
    """
    import importlib
    import inspect
    import typing

    from idkit.models import MODELS

    if name not in MODELS:
        return []
    build = importlib.import_module(MODELS[name]).build
    out: list[tuple[str, str]] = []
    try:
        hints = typing.get_type_hints(build)
    except Exception:  # unresolvable annotations: show the defaults only
        hints = {}
    for p in inspect.signature(build).parameters.values():
        if p.kind is inspect.Parameter.VAR_KEYWORD:
            out.append((f"**{p.name}", ""))
        elif p.default is not inspect.Parameter.empty:
            d = p.default
            text = d if isinstance(d, str) else repr(d)
            choices = typing.get_args(hints.get(p.name)) if typing.get_origin(hints.get(p.name)) is typing.Literal \
                else ()
            if choices:
                text += " (one of " + "|".join(str(c) for c in choices) + ")"
            out.append((p.name, text))
    return out


def _format_options(name: str) -> str:
    opts = build_options(name)
    return ", ".join(k if not v else f"{k}={v}" for k, v in opts)


def option_hint(name: str, signal: str, columns: list[str]) -> str | None:
    """A ``--option KEY=VALUE`` that renames a missing model signal ``signal`` to a column the log has.

    A build option whose default is ``signal`` and whose ``Literal`` choices
    include a column name of the log (``piezo_boucwen``: ``input="v"``, choices
    ``v|u``, log column ``u``) gives ``"--option input=u"``; else None.

    Parameters
    ----------
    name : str
        Model name.
    signal : str
        The model signal that has no column.
    columns : list of str
        The log's columns.
    """
    import importlib
    import inspect
    import typing

    from idkit.models import MODELS

    if name not in MODELS:
        return None
    build = importlib.import_module(MODELS[name]).build
    try:
        hints = typing.get_type_hints(build)
    except Exception:
        return None
    for p in inspect.signature(build).parameters.values():
        h = hints.get(p.name)
        if p.default == signal and typing.get_origin(h) is typing.Literal:
            for c in typing.get_args(h):
                if c != signal and c in columns:
                    return f"--option {p.name}={c}"
    return None


def parameter_rows(model: object) -> list[dict[str, object]]:
    """The parameter table of ``model`` as rows with PEtab-like keys.

    Keys: ``parameterId, nominalValue, lowerBound, upperBound, unit, parameterScale, description``.
    """
    rows = []
    for p in model.parameters:  # type: ignore[attr-defined]
        rows.append({"parameterId": p.name, "nominalValue": p.nominal, "lowerBound": p.lower, "upperBound": p.upper,
                     "unit": p.unit, "parameterScale": p.scale, "description": p.description})
    return rows


def models_main(argv: list[str]) -> int:
    """List the models ``idkit identify --model`` and the scenarios know."""
    OneLineParser(  # one error line with a "did you mean"
        prog="idkit models", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="List the declared plant models, each with its build options (name=default; pass them\n"
                    "as --option name=value to identify, predict, describe and linearize).",
        epilog="example:\n  idkit models\n  idkit describe piezo_boucwen --option input=u").parse_args(argv)
    import importlib

    from idkit.models import MODELS, plugin_models

    for name, module in MODELS.items():
        doc = (importlib.import_module(module).__doc__ or "").strip().splitlines()
        print(f"{name:<20} {doc[0] if doc else ''}")
        opts = _format_options(name)
        print(f"{'':<20} build options: {opts if opts else '(none)'}")
    for name, ep in plugin_models().items():
        if name not in MODELS:
            print(f"{name:<20} {ep.value} (installed plug-in, entry point group idkit.models)")
    print("(or any plant file: --model path/to/plant.py[:factory]; see docs/your_own_plant.md)")
    return 0


def _parse_options(items: list[str]) -> dict[str, object]:
    from idkit.design import parse_value

    out: dict[str, object] = {}
    for it in items:
        if "=" not in it:
            raise DesignError(f"--option {it!r} is not key=value", key="--option")
        k, v = it.split("=", 1)
        out[k.strip()] = parse_value(v.strip())
    return out


def describe_main(argv: list[str]) -> int:
    """Print a model's declaration; exit 1 when its parameter table has errors."""
    ap = OneLineParser(  # one error line with a "did you mean"
        prog="idkit describe", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Show a model's states, inputs, outputs, delays, build options and parameter table\n"
                    "(nominal, bounds, scale, unit); exit code 1 when the table has errors.",
        epilog="example:\n  idkit describe piezo_boucwen --option input=u\n"
               "  idkit describe ehs_pump --tsv ehs_parameters.tsv")
    ap.add_argument("model", help="model name, plug-in name or plant file path/to/plant.py[:factory]")
    ap.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                    help="model build option, see 'idkit models'; repeatable (default: the build defaults)")
    ap.add_argument("--tsv", metavar="FILE", help="write the parameter table as TSV (default: not written)")
    args = ap.parse_args(argv)
    if args.tsv is not None:  # before any work
        from idkit.jsonio import check_output_file

        check_output_file(args.tsv, option="--tsv",
                          inputs=[args.model.split(":")[0] if ".py" in args.model else None])
    from idkit.models import get_model

    try:
        m = get_model(args.model, **_parse_options(args.option))
    except TypeError as exc:
        raise DesignError(f"bad build option for {args.model}: {exc}", key="--option") from None
    print(f"model {m.name}")
    if build_options(args.model):
        print(f"  build options (defaults): {_format_options(args.model)}")
    for title, sigs in (("states", m.states), ("inputs", m.inputs), ("outputs", m.outputs)):
        items = ", ".join(f"{s.name} [{s.unit}]" + (f" |.| <= {s.limit:g}" if s.limit is not None else "")
                          for s in sigs)
        print(f"  {title}: {items}")
    if m.input_delays:
        print("  input delays: " + ", ".join(f"{k} {v:g} s" for k, v in m.input_delays.items()))
    if m.delays:
        print("  delayed arguments: " + ", ".join(
            f"{d.name} (tau {d.tau:g} s)" if d.constant else f"{d.name} (tau in [{d.tau_min:g}, {d.tau_max:g}] s)"
            for d in m.delays))
    if m.uses_input_rate:
        print("  reads the input rate du/dt (rate-driven block)")
    if m.invariants:
        print("  invariants of the exact solution: " + ", ".join(m.invariants))
    print(f"  {'parameter':<10} {'nominal':>12} {'lower':>12} {'upper':>12} {'scale':>5}  unit")
    for p in m.parameters:
        def f(x: float) -> str:
            return f"{x:12.4g}" if math.isfinite(x) else f"{x:>12}"
        print(f"  {p.name:<10} {f(p.nominal)} {f(p.lower)} {f(p.upper)} {p.scale:>5}  {p.unit}")
    issues = m.parameters.validate()
    for i in issues:
        print(f"  [{i.severity}] {i.name}: {i.message}")
    if args.tsv:
        rows = parameter_rows(m)
        keys = list(rows[0]) if rows else []
        text = "\t".join(keys) + "\n" + "".join("\t".join(str(r[k]) for k in keys) + "\n" for r in rows)
        out = Path(args.tsv)
        from idkit.jsonio import write_text_atomic

        write_text_atomic(out, text)
        print(f"wrote {out}")
    return 1 if any(i.severity == "error" for i in issues) else 0
