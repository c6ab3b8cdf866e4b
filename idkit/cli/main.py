"""The ``idkit`` command: a thin dispatcher that imports each command lazily.

Every command module exposes ``main(argv: list[str]) -> int``.  Errors of type
:class:`~idkit.errors.IdkitError` are printed as one line on stderr and turned
into the error's exit code (2 for bad input, 3 for unidentifiable parameters,
4 for a request over the memory budget, 1 for refuted or failed checks; the
table is docs/exit_codes.md).  Ctrl-C (SIGINT) exits 130 and SIGTERM 143,
both after the same clean-up: SIGTERM is turned into
:class:`~idkit.errors.Terminated` (a ``KeyboardInterrupt``), so every
``finally`` and staging folder is undone as for Ctrl-C.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import signal
import sys
from typing import Any, Iterator

__all__ = ["COMMANDS", "main", "OneLineParser", "did_you_mean", "usage_hint"]

# command -> (module, function, one-line help)
COMMANDS: dict[str, tuple[str, str, str]] = {
    "simulate": ("idkit.cli.simulate", "main", "simulate a design file's closed loops"),
    "identify": ("idkit.cli.identify", "identify_main", "identify model parameters from a CSV log"),
    "predict": ("idkit.cli.identify", "predict_main", "simulate identified parameters on another log"),
    "compare": ("idkit.cli.compare", "main", "compare identified models on a log: fit % per output and a plot"),
    "certify": ("idkit.cli.certify", "certify_main", "check a design's gain conditions and certify gains (writes only with --out)"),
    "verify": ("idkit.cli.certify", "verify_main", "re-check a certificate from its contents alone"),
    "run": ("idkit.cli.run", "main", "run an identify -> certify -> simulate pipeline"),
    "montecarlo": ("idkit.cli.montecarlo", "main", "run a design's closed loop over sampled parameters and gains"),
    "models": ("idkit.cli.describe", "models_main", "list the declared plant models and their build options"),
    "describe": ("idkit.cli.describe", "describe_main", "show a model's states, inputs, delays and parameters"),
    "linearize": ("idkit.cli.linearize", "linearize_main", "write a model's A, B, C, D at an operating point (JSON)"),
    "design-experiment": ("idkit.cli.design_experiment", "main", "design the input that shrinks the identification's intervals"),
    "tune": ("idkit.cli.tune", "main", "find the best certified gains of a design over its identified parameters"),
}


class OneLineParser(argparse.ArgumentParser):
    """An :class:`argparse.ArgumentParser` whose usage errors are one line (exit 2), like every other bad input.

    ``error`` raises :class:`~idkit.errors.DesignError` naming the command; the dispatcher prints it as
    ``idkit COMMAND: error: ...`` (``--help`` still prints the full help and exits 0).
    """

    def parse_known_args(self, args: Any = None, namespace: Any = None) -> Any:  # type: ignore[override]
        self._typed = list(sys.argv[1:] if args is None else args)  # for the hints of error()
        return super().parse_known_args(args, namespace)

    def error(self, message: str) -> None:  # type: ignore[override]
        from idkit.errors import DesignError

        raise DesignError(f"{' '.join(message.split())}{usage_hint(self, message)} (see {self.prog} --help)")


def usage_hint(parser: argparse.ArgumentParser, message: str) -> str:
    """A "did you mean" for an argparse error of ``parser`` ("" when nothing is close).

    Unrecognized options and invalid choices get the closest accepted ones; a missing required
    option gets the hint for any mistyped option on the command line (when the parser recorded it,
    as :class:`OneLineParser` does).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The parser that failed.
    message : str
        Its error message.
    """
    options = list(parser._option_string_actions)
    hint = _option_hint(message, options)
    typed = getattr(parser, "_typed", None)
    if hint or not typed or "arguments are required" not in message:
        return hint
    unknown = [w.split("=", 1)[0] for w in typed if w.startswith("--")]
    unknown = [w for w in unknown if not any(o.startswith(w) for o in options)]  # argparse takes prefixes
    return _option_hint("unrecognized arguments: " + " ".join(unknown), options) if unknown else ""


def did_you_mean(word: str, choices: list[str]) -> str:
    """``"; did you mean 'x'?"`` for the choices closest to ``word`` (difflib ratio >= 0.6), else ``""``.

    Parameters
    ----------
    word : str
        What was typed.
    choices : list of str
        What is accepted.
    """
    import difflib

    close = difflib.get_close_matches(word, choices, n=2, cutoff=0.6)
    return "; did you mean " + " or ".join(repr(c) for c in close) + "?" if close else ""


def _option_hint(message: str, options: list[str]) -> str:
    """A "did you mean" for argparse's unrecognized options and invalid choices ("" when none is close)."""
    import re

    if message.startswith("unrecognized arguments:"):
        typed = [w.split("=", 1)[0] for w in message.split(":", 1)[1].split() if w.startswith("-")]
        longs = [o for o in options if o.startswith("--")]
        hints = [did_you_mean(w, longs if w.startswith("--") else options)[2:] for w in typed]
        hints = [f"{w}: {h}" if len(typed) > 1 else h for w, h in zip(typed, hints) if h]
        return "; " + "; ".join(hints) if hints else ""
    m = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
    if m:
        return did_you_mean(m.group(1), re.findall(r"'([^']*)'", m.group(2)))
    return ""


def _usage() -> str:
    lines = ["usage: idkit [--version] COMMAND [options]", "", "commands:"]
    lines += [f"  {name:<10} {helptext}" for name, (_, _, helptext) in COMMANDS.items()]
    lines.append("\n'idkit COMMAND --help' shows a command's options and an example; 'idkit --version' the version.")
    return "\n".join(lines)


def _raise_terminated(signum: int, frame: Any) -> None:
    from idkit.errors import Terminated

    raise Terminated()


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """While the command runs, SIGTERM raises :class:`~idkit.errors.Terminated` in the main thread."""
    try:
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``idkit`` console script."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "-V", "--version"):
        if args and args[0] in ("-V", "--version"):
            from idkit import __version__

            return _write_held("--version", io.StringIO(f"idkit {__version__}\n"), 0)
        return _write_held("--help", io.StringIO(_usage() + "\n"), 0 if args else 2)
    cmd, rest = args[0], args[1:]
    if cmd not in COMMANDS:
        hint = did_you_mean(cmd, list(COMMANDS))
        print(f"idkit: error: unknown command {cmd!r}{hint}\n{_usage()}", file=sys.stderr)
        return 2
    from idkit.errors import IdkitError

    module, func, _ = COMMANDS[cmd]
    from idkit.errors import Terminated

    # argparse drops a failed write of its help silently: hold the text and write it here, where it is checked
    held = io.StringIO() if {"-h", "--help"} & set(rest) else None
    try:
        with _sigterm_as_interrupt(), (contextlib.redirect_stdout(held) if held else contextlib.nullcontext()):
            code = int(getattr(importlib.import_module(module), func)(rest) or 0)
        if held is not None:
            return _write_held(cmd, held, code)
        sys.stdout.flush()  # a full stdout (/dev/full) fails here, inside the handlers below
        return code
    except IdkitError as exc:
        from idkit.text import one_line  # always one line, spaces kept, control characters escaped

        print(f"idkit {cmd}: error: {one_line(exc)}", file=sys.stderr)
        return exc.exit_code
    except Terminated:
        print(f"idkit {cmd}: terminated (SIGTERM); nothing written", file=sys.stderr)
        return Terminated.exit_code
    except KeyboardInterrupt:
        print(f"idkit {cmd}: interrupted; nothing written", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into head & co.
        _stdout_to_devnull()
        return 0
    except OSError as exc:
        return _write_failure(cmd, exc)
    except SystemExit:  # --help: its text may not fit either; argparse's exit stands once it is written
        if _write_held(cmd, held, 0) != 0:
            return 2
        raise


def _stdout_to_devnull() -> None:
    """Point stdout at /dev/null, so that Python's flush at exit does not fail a second time."""
    import os

    with contextlib.suppress(OSError, ValueError):
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def _write_held(cmd: str, held: "io.StringIO | None", code: int) -> int:
    """Write held text (``--help``, the usage, the version) to stdout and flush it: ``code``, ``code`` when
    the reader went away (a closed pipe), or one line (exit 2) when the write fails."""
    try:
        if held is not None:
            sys.stdout.write(held.getvalue())
        sys.stdout.flush()
    except BrokenPipeError:  # piped into head & co.
        _stdout_to_devnull()
        return code
    except OSError as exc:
        return _write_failure(cmd, exc)
    return code


#: errno values of a write that the disk, quota or device refused (one line, exit 2, nothing replaced).
_WRITE_ERRNOS = ("ENOSPC", "EDQUOT", "EFBIG", "EIO", "EROFS")


def _write_failure(cmd: str, exc: OSError) -> int:
    """One line for a write the system refused (a full disk, /dev/full as stdout); re-raise anything else."""
    import errno

    if exc.errno not in {getattr(errno, n) for n in _WRITE_ERRNOS if hasattr(errno, n)}:
        raise exc
    if exc.filename:
        msg = f"cannot write {exc.filename}: {exc.strerror}; the previous output is kept"
    else:  # a print() (stdout on a full device, /dev/full) or a writer that does not name its file
        msg = f"cannot write standard output or an output file: {exc.strerror}; no file was replaced"
        _stdout_to_devnull()
    with contextlib.suppress(OSError):
        print(f"idkit {cmd}: error: {' '.join(msg.split())}", file=sys.stderr)
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
