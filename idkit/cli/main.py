"""The ``idkit`` command: a thin dispatcher that imports each command lazily.

Every command module exposes ``main(argv: list[str]) -> int``.  Errors of type
:class:`~idkit.errors.IdkitError` are printed as one line on stderr and turned
into the error's exit code (2 for bad input, 3 for unidentifiable parameters,
1 for refuted or failed checks).
"""
from __future__ import annotations

import importlib
import sys

__all__ = ["COMMANDS", "main"]

# command -> (module, function, one-line help)
COMMANDS: dict[str, tuple[str, str, str]] = {
    "simulate": ("idkit.cli.simulate", "main", "simulate a design file's closed loops"),
    "identify": ("idkit.cli.identify", "identify_main", "identify model parameters from a CSV log"),
    "predict": ("idkit.cli.identify", "predict_main", "simulate identified parameters on another log"),
    "certify": ("idkit.cli.certify", "certify_main", "check a design's gain conditions and certify gains"),
    "verify": ("idkit.cli.certify", "verify_main", "re-check a certificate from its contents alone"),
    "run": ("idkit.cli.run", "main", "run an identify -> certify -> simulate pipeline"),
    "models": ("idkit.cli.describe", "models_main", "list the declared plant models"),
    "describe": ("idkit.cli.describe", "describe_main", "show a model's states, inputs, delays and parameters"),
}


def _usage() -> str:
    lines = ["usage: idkit COMMAND [options]", "", "commands:"]
    lines += [f"  {name:<10} {helptext}" for name, (_, _, helptext) in COMMANDS.items()]
    lines.append("\n'idkit COMMAND --help' shows a command's options.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``idkit`` console script."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(_usage())
        return 0 if args else 2
    cmd, rest = args[0], args[1:]
    if cmd not in COMMANDS:
        print(f"idkit: error: unknown command {cmd!r}\n{_usage()}", file=sys.stderr)
        return 2
    from idkit.errors import IdkitError

    module, func, _ = COMMANDS[cmd]
    try:
        return int(getattr(importlib.import_module(module), func)(rest) or 0)
    except IdkitError as exc:
        print(f"idkit {cmd}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"idkit {cmd}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into head & co.
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
