"""Load a user's own Python files: plant files and scenario files.

A plant file (``--model path/to/plant.py`` or ``path/to/plant.py:factory``) and a
scenario file (``scenario = "path/to/my_scenario.py"`` in a design file) are
**Python that runs as code**, the way pytest runs a ``conftest.py``: only load
files you trust.  Design files (TOML) and logs (CSV) stay data and are never
executed.

Every mistake in a user file is reported as one line ``FILE:LINE: message``
(:class:`UserFileError`, exit code 2): a syntax error, an exception raised
while the file runs or while its factory runs, a missing factory, an option the
factory does not take, a factory returning something other than a
:class:`~idkit.model.Model`, and a parameter declared without finite bounds.
"""
from __future__ import annotations

import ast
import hashlib
import importlib.util
import inspect
import math
import sys
import traceback
from pathlib import Path
from types import ModuleType, TracebackType
from typing import Any, Callable, Mapping

from idkit.errors import DesignError, IdkitError

__all__ = ["UserFileError", "looks_like_path", "split_spec", "resolve_path", "load_module", "call_factory",
           "build_user_model", "check_model", "referenced_files"]

_CACHE: dict[tuple[str, int, int], ModuleType] = {}


class UserFileError(DesignError):
    """A mistake in a user's plant or scenario file, printed as ``FILE:LINE: message``.

    Parameters
    ----------
    message : str
        What is wrong (one line).
    file : str
        The user file.
    line : int, optional
        Line number in ``file`` (1-based).
    """

    def __init__(self, message: str, *, file: str, line: int | None = None) -> None:
        self.file = file
        self.key = None
        self.line = line
        where = f"{file}:{line}" if line else file
        IdkitError.__init__(self, f"{where}: {' '.join(str(message).split())}")


def looks_like_path(text: str) -> bool:
    """Whether a ``--model`` / ``scenario`` value names a file rather than a registered name.

    A value is a path when it ends in ``.py`` (optionally followed by ``:factory``)
    or contains a path separator.
    """
    path, _ = split_spec(text)
    return path.endswith(".py") or "/" in path or "\\" in path


def referenced_files(data: Any, base: str | Path | None = None) -> list[str]:
    """Every existing file a design or pipeline names: plant and scenario files, CSV references, result files.

    Each string value anywhere in ``data`` (tables and lists, walked recursively) that names a
    file (``path/to/plant.py:factory`` counts as ``path/to/plant.py``; a relative path is taken
    against ``base``, default the working directory) is listed, so an output folder can refuse to
    replace it (see :func:`idkit.jsonio.check_not_an_input`).

    Parameters
    ----------
    data : Any
        Parsed TOML (a dict), ideally after the paths were resolved.
    base : str or Path, optional
        Folder relative paths are taken against.

    Returns
    -------
    list of str
        The files, in the order found, without repeats.
    """
    out: list[str] = []
    stack = [data]
    while stack:
        node = stack.pop()
        if isinstance(node, dict):
            stack.extend(reversed(list(node.values())))
        elif isinstance(node, (list, tuple)):
            stack.extend(reversed(list(node)))
        elif isinstance(node, str) and 0 < len(node) < 4096 and "\0" not in node:
            path = Path(split_spec(node)[0]).expanduser()
            if not path.is_absolute() and base is not None:
                path = Path(base) / path
            try:
                if path.is_file() and str(path) not in out:
                    out.append(str(path))
            except (OSError, ValueError):
                continue
    return out


def split_spec(text: str, default: str = "build") -> tuple[str, str]:
    """Split ``path/to/file.py:factory`` into ``(path, factory)`` (``factory`` defaults to ``default``)."""
    head, sep, tail = text.rpartition(":")
    if sep and head.endswith(".py") and tail.isidentifier():
        return head, tail
    return text, default


def resolve_path(path: str, base: str | Path | None = None) -> Path:
    """``path`` made absolute: relative paths are taken against ``base`` (a directory) or the cwd."""
    p = Path(path).expanduser()
    if not p.is_absolute() and base is not None:
        p = Path(base) / p
    return p.resolve()


def _user_line(tb: TracebackType | None, file: str) -> int | None:
    """Line of the innermost traceback frame that runs in ``file``."""
    line = None
    for fs in traceback.extract_tb(tb):
        try:
            same = Path(fs.filename).resolve() == Path(file)
        except (OSError, ValueError):
            same = False
        if same:
            line = fs.lineno
    return line


def _describe(exc: BaseException) -> str:
    if isinstance(exc, IdkitError):
        return f"{type(exc).__name__}: {exc}"
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def load_module(path: str | Path, *, base: str | Path | None = None, what: str = "file") -> ModuleType:
    """Run a user's Python file as a module (cached while the file is unchanged).

    Parameters
    ----------
    path : str or Path
        The ``.py`` file.
    base : str or Path, optional
        Directory relative paths are taken against (default: the cwd).
    what : str
        What the file is, for error messages (``"plant file"``, ``"scenario file"``).

    Returns
    -------
    module
        The executed module (registered in ``sys.modules`` so dataclasses work).

    Raises
    ------
    UserFileError
        Missing file, not a ``.py`` file, syntax error, or an exception while it runs.
    """
    p = resolve_path(str(path), base)
    f = str(p)
    if p.is_dir():
        raise UserFileError(f"is a directory, not a {what} (give the .py file)", file=f)
    from idkit.textfiles import refuse_special_file

    refuse_special_file(f, UserFileError, what)  # a named pipe would block the read
    if not p.is_file():
        raise UserFileError(f"{what} not found", file=f)
    if p.suffix != ".py":
        raise UserFileError(f"a {what} must be a Python file ending in .py", file=f)
    st = p.stat()
    key = (f, st.st_mtime_ns, st.st_size)
    if key in _CACHE:
        return _CACHE[key]
    source = p.read_text(encoding="utf-8", errors="replace")
    try:
        compile(source, f, "exec")
    except SyntaxError as exc:
        raise UserFileError(f"syntax error: {exc.msg}", file=f, line=exc.lineno) from None
    name = f"idkit_user_{p.stem}_{hashlib.sha1(f.encode()).hexdigest()[:10]}"
    spec = importlib.util.spec_from_file_location(name, f)
    if spec is None or spec.loader is None:  # pragma: no cover - spec_from_file_location of a .py file
        raise UserFileError(f"cannot load this {what}", file=f)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    # a plant or scenario file is code, not data: say so each time one runs (issue 12)
    print(f"idkit: loading user code from {f}", file=sys.stderr)
    try:
        spec.loader.exec_module(module)
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - a user file may raise anything (KeyboardInterrupt passes)
        sys.modules.pop(name, None)
        raise UserFileError(f"error while running the {what}: {_describe(exc)}", file=f,
                            line=_user_line(exc.__traceback__, f)) from None
    _CACHE[key] = module
    return module


def _def_line(obj: Any) -> int | None:
    code = getattr(obj, "__code__", None)
    return getattr(code, "co_firstlineno", None)


def call_factory(factory: Callable[..., Any], options: Mapping[str, Any], *, file: str, name: str) -> Any:
    """Call a user factory with keyword options, reporting mistakes as ``FILE:LINE`` errors.

    Parameters
    ----------
    factory : callable
        The user's ``build`` (or named factory).
    options : mapping
        Keyword options (``--option key=value``, ``[plant.options]``).
    file : str
        The user file (for messages).
    name : str
        The factory's name (for messages).

    Raises
    ------
    UserFileError
        An option the factory does not take, or an exception raised inside it.
    """
    line = _def_line(factory)
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        sig = None
    if sig is not None:
        params = sig.parameters.values()
        if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
            takes = [p.name for p in params if p.kind in (inspect.Parameter.KEYWORD_ONLY,
                                                         inspect.Parameter.POSITIONAL_OR_KEYWORD)]
            for k in options:
                if k not in takes:
                    raise UserFileError(f"{name}() takes no option {k!r} (its options: {', '.join(takes) or 'none'})",
                                        file=file, line=line)
        missing = [p.name for p in params if p.default is inspect.Parameter.empty
                   and p.kind in (inspect.Parameter.KEYWORD_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
                   and p.name not in options]
        if missing:
            raise UserFileError(f"{name}() needs option {missing[0]!r} (pass --option {missing[0]}=VALUE)",
                                file=file, line=line)
    try:
        return factory(**dict(options))
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - the user's exception with its line (not Ctrl-C)
        raise UserFileError(f"{name}() raised {_describe(exc)}", file=file,
                            line=_user_line(exc.__traceback__, file) or line) from None


def _parameter_lines(file: str) -> dict[str, int]:
    """Line of each ``.parameter("name", ...)`` call in a file (first occurrence)."""
    try:
        tree = ast.parse(Path(file).read_text(encoding="utf-8", errors="replace"))
    except (OSError, SyntaxError):
        return {}
    out: dict[str, int] = {}
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "parameter"
                and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            out.setdefault(node.args[0].value, node.lineno)
    return out


def check_model(model: Any, *, file: str, line: int | None, name: str) -> Any:
    """Check what a user factory returned: a :class:`~idkit.model.Model` whose parameters all have finite bounds.

    Parameters
    ----------
    model : object
        The factory's return value.
    file : str
        The user file.
    line : int or None
        Line of the factory's ``def``.
    name : str
        The factory's name.

    Returns
    -------
    Model
        ``model`` itself.

    Raises
    ------
    UserFileError
        Not a Model, or a parameter with an infinite bound.
    """
    from idkit.model import Model

    if not isinstance(model, Model):
        hint = " (did you forget `return b.build()`?)" if model is None or type(model).__name__ == "ModelBuilder" else ""
        raise UserFileError(f"{name}() returned {type(model).__name__}, not an idkit Model{hint}", file=file,
                            line=line)
    lines = _parameter_lines(file)
    for p in model.parameters:
        if not (math.isfinite(p.lower) and math.isfinite(p.upper)):
            which = "no bounds" if not (math.isfinite(p.lower) or math.isfinite(p.upper)) else \
                ("no upper bound" if math.isfinite(p.lower) else "no lower bound")
            raise UserFileError(f"parameter {p.name!r} has {which}: give finite lower= and upper= (identification "
                                f"and the interval corners need them)", file=file, line=lines.get(p.name, line))
    return model


def build_user_model(spec: str, options: Mapping[str, Any] | None = None, *, base: str | Path | None = None) -> Any:
    """Build a plant from a user file ``path/to/plant.py[:factory]``.

    Parameters
    ----------
    spec : str
        The file, optionally with ``:factory`` (default ``build``).
    options : mapping, optional
        Keyword options for the factory.
    base : str or Path, optional
        Directory a relative path is taken against (the design file's folder).

    Returns
    -------
    Model
        The checked model.

    Raises
    ------
    UserFileError
        Any mistake in the file (see the module docstring).
    """
    path, attr = split_spec(spec)
    module = load_module(path, base=base, what="plant file")
    file = str(resolve_path(path, base))
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise UserFileError(f"no function {attr!r}: a plant file defines {attr}(**options) -> Model, built with "
                            f"idkit.ModelBuilder", file=file, line=1)
    out = call_factory(factory, options or {}, file=file, name=attr)
    return check_model(out, file=file, line=_def_line(factory), name=attr)
