"""Files shared by the commands: plain JSON in and out, checked output paths, atomic folders.

Reading: :func:`read_json` turns every way a JSON input can fail (missing,
a directory, unreadable, not UTF-8, too large, too deeply nested, an integer
too long to convert, ``NaN`` tokens, invalid syntax) into one-line
:class:`~idkit.errors.DataError` naming the file.

Writing: :func:`check_output_file` and :func:`check_output_dir` are called
before any work starts; :func:`write_json_atomic` writes through a temporary
file and a rename; :func:`staged_directory` builds a whole output folder beside
the target and renames it into place, so ``out`` holds either the previous
folder or the complete new one, never a mix.  Outputs get mode ``0666 & ~umask``
(0644 with the usual umask).
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from fractions import Fraction
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np

from idkit.errors import DataError, OutputError
from idkit.textfiles import read_text_capped

__all__ = ["to_jsonable", "write_json_atomic", "write_text_atomic", "staged_directory", "read_json", "check_output_file",
           "check_not_an_input", "check_output_dir", "file_mode", "MAX_JSON_BYTES"]

#: Largest JSON input read (result files, certificates).
MAX_JSON_BYTES = 256 * 2**20


def to_jsonable(x: Any) -> Any:
    """``x`` as plain JSON data.

    Arrays become lists, numpy scalars Python numbers, non-finite floats ``None``
    (JSON has no NaN), complex numbers ``[re, im]`` and fractions their exact text.
    """
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, complex):
        return [to_jsonable(x.real), to_jsonable(x.imag)]
    if isinstance(x, Fraction):
        return str(x)
    return x


def _umask() -> int:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)  # no /proc: read it by setting and restoring
    os.umask(mask)
    return mask


def file_mode(directory: bool = False) -> int:
    """Mode of new outputs: ``0o666`` (``0o777`` for a folder) less the process umask."""
    return (0o777 if directory else 0o666) & ~_umask()


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


class DuplicateKeyError(ValueError):
    """A JSON object names the same key twice (``json`` would silently keep the last)."""


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise DuplicateKeyError(f"duplicate key {k[:60]!r} in one object (ambiguous: which one counts?)")
        out[k] = v
    return out


def read_json(path: str | Path, *, what: str = "JSON file") -> Any:
    """Read a JSON file, every failure as one-line :class:`DataError` naming the file.

    Parameters
    ----------
    path : str or Path
        The file; a UTF-8 byte-order mark is accepted.
    what : str
        What the file should be, for the messages (``"certificate"``...).
    """
    p = str(path)
    if not p:
        raise DataError(f"empty file name (expected a {what})")
    text = read_text_capped(p, MAX_JSON_BYTES, DataError, what)
    try:
        return json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_no_duplicates)
    except DuplicateKeyError as exc:
        raise DataError(f"not valid JSON for idkit: {exc}", file=p) from None
    except json.JSONDecodeError as exc:
        raise DataError(f"not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})", file=p) from None
    except RecursionError:
        raise DataError("not valid JSON for idkit: nested too deeply", file=p) from None
    except ValueError as exc:  # NaN/Infinity tokens, integers too long to convert
        raise DataError(f"not valid JSON: {str(exc).split(';')[0]}", file=p) from None


def _nearest_existing(p: Path) -> Path:
    q = p.absolute()
    while not q.exists() and q != q.parent:
        q = q.parent
    return q


def _check_names(p: Path, option: str) -> None:
    """Each component of ``p`` fits the file system's name limit with room for the staging names."""
    for part in p.parts:  # the staging names add about 40 characters to the last one
        if len(part.encode("utf-8", "surrogateescape")) + 40 > 255:
            raise OutputError(f"name {part[:20]}... is too long ({len(part)} characters; at most 215)",
                              path=str(p)[:60] + "...", option=option)


def _check_parent(p: Path, option: str) -> None:
    """The folder that will hold ``p`` exists (or can be made) and is writable.

    Besides the permission bits, a staging entry as long as the ones the
    writers make beside ``p`` is created and removed in the nearest existing
    folder, so a file system that refuses new entries (``/proc``, read-only),
    a name too long for it, or a symbolic-link loop on the way is refused
    before any work.
    """
    parent = p.parent if str(p.parent) else Path(".")
    q = p.absolute()
    while q != q.parent:  # a dangling link or a loop (e.g. loopA -> loopB -> loopA) on the way
        if q.is_symlink() and not q.exists():
            raise OutputError(f"{q} is a dangling symbolic link or a symbolic-link loop", path=str(p), option=option)
        q = q.parent
    anc = _nearest_existing(parent)
    if not anc.is_dir():
        raise OutputError(f"{anc} is a file, not a folder", path=str(p), option=option)
    if not os.access(anc, os.W_OK | os.X_OK):
        raise OutputError(f"folder {anc} is not writable", path=str(p), option=option)
    try:
        probe = tempfile.mkdtemp(prefix=f".idkit-probe-{p.name}.{os.getpid()}.", dir=anc)
        os.rmdir(probe)
    except OSError as exc:
        raise OutputError(f"cannot create files in {anc} ({exc.strerror or exc})", path=str(p)[:200],
                          option=option) from None


def _real(p: str | Path) -> Path:
    try:
        return Path(os.path.realpath(p))
    except (OSError, ValueError, RuntimeError):
        return Path(p).absolute()


def check_not_an_input(path: str | Path, inputs: Iterable[str | Path | None], *, directory: bool,
                       option: str = "--out") -> None:
    """Refuse an output ``path`` that is one of the command's ``inputs``, or (a folder) holds one of them.

    Compared after resolving symbolic links (and, for an existing file, by
    device and inode, so a hard link is caught too).  ``--force`` does not
    lift this: an output never replaces or deletes the files it is made from.

    Parameters
    ----------
    path : str or Path
        The output file or folder.
    inputs : iterable of str or Path or None
        Every file the command reads (design, logs, params, gains, certificate); None entries are skipped.
    directory : bool
        Whether ``path`` is a folder (then an input anywhere below it is refused).
    option : str
        The option named in the message.

    Raises
    ------
    OutputError
        When ``path`` is or contains an input (exit 2).
    """
    out = _real(path)
    for inp in inputs:
        if inp is None or not str(inp).strip():
            continue
        src = _real(inp)
        same = src == out
        if not same:
            with contextlib.suppress(OSError, ValueError):
                same = os.path.isfile(inp) and os.path.exists(path) and os.path.samefile(inp, path)
        if same:
            raise OutputError(f"is the input {inp} (an output never replaces its input)", path=str(path),
                              option=option)
        if directory and out in src.parents:
            raise OutputError(f"contains the input {inp} (an output folder never replaces one holding its "
                              "inputs, even with --force)", path=str(path), option=option)


def check_output_file(path: str | Path | None, *, option: str = "--out",
                      inputs: Iterable[str | Path | None] = ()) -> Path:
    """Check, before any work, that a file can be written at ``path``.

    Refused: an empty path, an existing directory, a path below a file, a
    parent that cannot be written (missing parents are created at write time),
    one of the command's ``inputs`` (see :func:`check_not_an_input`).

    Raises
    ------
    OutputError
        With the option and the path.
    """
    if path is None or not str(path).strip():
        raise OutputError("empty path", path="" if path is None else str(path), option=option)
    p = Path(path)
    _check_names(p, option)
    check_not_an_input(p, inputs, directory=False, option=option)
    if p.is_dir():
        raise OutputError("is an existing directory (a file is written here)", path=str(p), option=option)
    if p.exists() and not os.access(p, os.W_OK):
        raise OutputError("exists and is not writable", path=str(p), option=option)
    _check_parent(p, option)
    return p


def check_output_dir(path: str | Path | None, *, force: bool = False, option: str = "--out",
                     inputs: Iterable[str | Path | None] = ()) -> Path:
    """Check, before any work, that an output folder can be (re)placed at ``path``.

    Refused: an empty path, an existing file, an existing non-empty folder
    without ``force``, a parent that cannot be written, a folder that is or
    holds one of the command's ``inputs`` (even with ``force``; see
    :func:`check_not_an_input`).

    Raises
    ------
    OutputError
        With the option and the path.
    """
    if path is None or not str(path).strip():
        raise OutputError("empty path (name an output folder)", path="" if path is None else str(path),
                          option=option)
    p = Path(path)
    _check_names(p, option)
    check_not_an_input(p, inputs, directory=True, option=option)
    if p.exists() and not p.is_dir():
        raise OutputError("is an existing file (a folder is written here)", path=str(p), option=option)
    if p.is_dir() and any(p.iterdir()) and not force:
        raise OutputError("folder exists and is not empty (use --force to replace it whole)", path=str(p),
                          option=option)
    if p.absolute() == Path.cwd() or p.absolute() in Path.cwd().parents:
        raise OutputError("is the working directory or one of its parents", path=str(p), option=option)
    _check_parent(p, option)
    return p


def write_json_atomic(path: str | Path, data: Any, indent: int = 1) -> None:
    """Write ``to_jsonable(data)`` to ``path`` through a temporary file and a rename.

    Parameters
    ----------
    path : str or Path
        Destination; its directory is created if needed.
    data : Any
        Data to write.
    indent : int
        JSON indentation.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=str(p.parent))
    try:
        os.fchmod(fd, file_mode())
        with os.fdopen(fd, "w") as fh:
            json.dump(to_jsonable(data), fh, indent=indent, allow_nan=False)
            fh.write("\n")
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename (mode as :func:`file_mode`)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=str(p.parent))
    try:
        os.fchmod(fd, file_mode())
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_stale(parent: Path, prefix: str, name: str) -> None:
    """Remove staging folders of ``name`` left by processes that no longer run (killed with SIGKILL)."""
    try:
        entries = list(parent.iterdir())
    except OSError:
        return
    for e in entries:
        n = e.name
        if not n.startswith(f"{prefix}{name}.") or not e.is_dir():
            continue
        try:
            pid = int(n[len(prefix) + len(name) + 1:].split(".")[0])
        except ValueError:
            continue
        if pid != os.getpid() and not _pid_alive(pid):
            shutil.rmtree(e, ignore_errors=True)


@contextlib.contextmanager
def staged_directory(out: str | Path, prefix: str = ".idkit-", *, force: bool = False,
                     inputs: Iterable[str | Path | None] = ()) -> Iterator[Path]:
    """Build a command's output folder beside ``out``, then rename it into place.

    ``out`` ends up holding either what it held before (on any error, Ctrl-C
    or SIGTERM the staging folder is removed) or exactly the files written in
    the block: an existing folder is never merged into.  An existing
    non-empty ``out`` is refused unless ``force``, which replaces it whole (the
    old folder is moved aside and removed after the new one is in place).
    Staging folders left by a killed process are removed on the next run.

    Parameters
    ----------
    out : str or Path
        Destination folder (missing parents are created).
    prefix : str
        Prefix of the staging folder's name (``<prefix><name>.<pid>.<random>``).
    force : bool
        Replace an existing non-empty ``out``.
    inputs : iterable of str or Path or None
        The command's input files: ``out`` must neither be nor hold one (checked again before replacing).

    Raises
    ------
    OutputError
        When ``out`` cannot be used (see :func:`check_output_dir`).
    """
    inputs = list(inputs)
    dest = check_output_dir(out, force=force, inputs=inputs)
    dest.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale(dest.parent, prefix, dest.name)
    tmp = Path(tempfile.mkdtemp(prefix=f"{prefix}{dest.name}.{os.getpid()}.", dir=dest.parent))
    old: Path | None = None
    try:
        yield tmp
        mode, dmode = file_mode(), file_mode(directory=True)
        os.chmod(tmp, dmode)
        for f in tmp.rglob("*"):
            os.chmod(f, dmode if f.is_dir() else mode)
        if dest.exists():
            check_output_dir(dest, force=force, inputs=inputs)  # something may have appeared while the work ran
            old = Path(tempfile.mkdtemp(prefix=f"{prefix}{dest.name}.{os.getpid()}.old.", dir=dest.parent))
            os.replace(dest, old / "previous")
        try:
            os.replace(tmp, dest)
        except BaseException as exc:
            if old is not None and not dest.exists():
                os.replace(old / "previous", dest)
            if isinstance(exc, OSError):  # another run put a folder there meanwhile
                raise OutputError(f"could not be put in place ({exc.strerror}): another run wrote it meanwhile; "
                                  "nothing written", path=str(dest)) from None
            raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
