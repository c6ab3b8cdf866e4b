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
import errno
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

__all__ = ["to_jsonable", "write_json_atomic", "write_text_atomic", "replaced_atomically", "remove_stale_temps",
           "staged_directory", "read_json", "check_output_file",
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
    if p.parent.is_dir():  # a previous folder a killed --force left moved aside comes back first
        _recover_stale(p.parent, ".idkit-", p.name)
    if p.exists() and not p.is_dir():
        raise OutputError("is an existing file (a folder is written here)", path=str(p), option=option)
    if p.is_dir() and any(p.iterdir()) and not force:
        raise OutputError("folder exists and is not empty (use --force to replace it whole)", path=str(p),
                          option=option)
    if p.absolute() == Path.cwd() or p.absolute() in Path.cwd().parents:
        raise OutputError("is the working directory or one of its parents", path=str(p), option=option)
    _check_parent(p, option)
    return p


def _write_error(exc: OSError, dest: Path) -> OutputError:
    """A write the system refused (ENOSPC, EDQUOT, EIO...) as one line naming the output; nothing was replaced."""
    what = f" ({Path(exc.filename).name})" if exc.filename else ""
    return OutputError(f"cannot be written{what}: {exc.strerror or exc}; the previous output is kept",
                       path=str(dest), option="output")


#: Infix of the temporary files of :func:`replaced_atomically` (found again by :func:`remove_stale_temps`).
_TEMP_INFIX = ".idkit-tmp"


def remove_stale_temps(path: str | Path) -> None:
    """Remove the temporary files of ``path`` that killed writers left (their ``flock`` can be taken).

    A live writer holds an exclusive lock on its temporary file, so only those of ended processes
    (SIGKILL, power loss) are removed.
    """
    import fcntl

    p = Path(path)
    head = f".{p.name}."
    try:
        entries = [e for e in p.parent.iterdir() if e.name.startswith(head) and _TEMP_INFIX in e.name[len(head):]]
    except OSError:
        return
    for e in entries:
        try:
            fd = os.open(e, os.O_RDONLY | os.O_NOFOLLOW)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            os.unlink(e)
        except OSError:
            pass
        finally:
            os.close(fd)


@contextlib.contextmanager
def replaced_atomically(path: str | Path, suffix: str = "") -> Iterator[Path]:
    """A temporary file beside ``path`` to write; renamed onto ``path`` when the block ends without error.

    The temporary file (``.<name>.<random>.idkit-tmp<suffix>``, mode :func:`file_mode`) is locked
    with ``flock`` while it is written, and the ones killed writers left are removed first
    (:func:`remove_stale_temps`), so a SIGKILL leaves nothing behind for long.  On an error the
    temporary file is removed and ``path`` keeps what it held; a write the system refuses
    (a full disk) is an :class:`~idkit.errors.OutputError` naming ``path``.

    Parameters
    ----------
    path : str or Path
        Destination; its folder is created when missing.
    suffix : str
        End of the temporary name (``".png"``: some writers choose the format from it).
    """
    import fcntl

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(p)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=f"{_TEMP_INFIX}{suffix}", dir=str(p.parent))
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.fchmod(fd, file_mode())
        yield Path(tmp)
        os.replace(tmp, p)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise _write_error(exc, p) from None
        raise
    finally:
        os.close(fd)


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
    with replaced_atomically(path) as tmp, open(tmp, "w") as fh:
        json.dump(to_jsonable(data), fh, indent=indent, allow_nan=False)
        fh.write("\n")


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename (mode as :func:`file_mode`)."""
    with replaced_atomically(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)


#: Suffix of the lock file beside each staging folder (see :func:`staged_directory`).
_LOCK_SUFFIX = ".lock"
_RENAME_EXCHANGE = 2  # renameat2 flag (Linux): swap two paths atomically


def _owner_lock(path: Path, record: dict[str, Any]) -> int:
    """Create ``path`` (exclusive) holding ``record`` as JSON and an exclusive ``flock``; the fd keeps the lock.

    The kernel drops the lock when the owning process ends however it ends (SIGKILL too, in any PID
    namespace), so a lock that can be taken belongs to nobody alive.
    """
    import fcntl

    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.write(fd, json.dumps(record).encode())
    except BaseException:
        os.close(fd)
        os.unlink(path)
        raise
    return fd


def _abandoned(lock: Path) -> dict[str, Any] | None:
    """The record of a lock file whose owner has ended (its lock can be taken), else None (alive, unreadable)."""
    import fcntl

    try:
        fd = os.open(lock, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return None  # its owner still runs
        try:
            rec = json.loads(os.read(fd, 65536).decode() or "{}")
        except (OSError, ValueError):
            return None
        return rec if isinstance(rec, dict) else None
    finally:
        os.close(fd)


def _recover_stale(parent: Path, prefix: str, name: str) -> None:
    """Undo what processes killed while staging ``parent/name`` left (SIGKILL, power loss).

    Each staging folder has a lock file beside it naming the output; only folders whose lock
    can be taken (their owner has ended) are touched, so a live run's staging folder is never
    removed, whatever its name or PID.  A previous folder moved aside by a run killed before the
    new one was renamed in is renamed back into place when ``name`` is missing; anything else
    the dead run left is removed.
    """
    try:
        locks = [e for e in parent.iterdir() if e.name.startswith(prefix) and e.name.endswith(_LOCK_SUFFIX)]
    except OSError:
        return
    for lock in locks:
        rec = _abandoned(lock)
        if rec is None or rec.get("out") != name:
            continue
        dest = parent / name
        aside = parent / str(rec["aside"]) if rec.get("aside") else None
        if aside is not None and aside.is_dir() and not os.path.lexists(dest):
            with contextlib.suppress(OSError):
                os.rename(aside, dest)  # the previous folder comes back
        for d in (parent / str(rec.get("stage", "")), aside):
            if d is not None and d != parent and d.name.startswith(prefix) and d.is_dir():
                shutil.rmtree(d, ignore_errors=True)
        with contextlib.suppress(OSError):
            lock.unlink()


def _exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths in one atomic step (Linux ``renameat2``); False where that is not supported."""
    import ctypes

    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd = -100
    if fn(at_fdcwd, os.fsencode(str(a)), at_fdcwd, os.fsencode(str(b)), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):  # this file system cannot exchange
        return False
    raise OSError(err, os.strerror(err), str(b))


def _put_in_place(tmp: Path, dest: Path, lock_fd: int, record: dict[str, Any]) -> Path | None:
    """Rename ``tmp`` to ``dest``; an existing ``dest`` is swapped out atomically and returned (to be removed).

    Where the file system cannot exchange, ``dest`` is first moved aside to a name recorded in the
    lock file, so a crash between the two renames is undone by the next run (the previous folder
    renamed back), never lost.
    """
    if not dest.exists():
        os.replace(tmp, dest)
        return None
    if _exchange(tmp, dest):
        return tmp  # now holds the previous folder
    aside = dest.parent / f"{record['stage']}.old"
    record["aside"] = aside.name
    os.ftruncate(lock_fd, 0)
    os.pwrite(lock_fd, json.dumps(record).encode(), 0)
    os.fsync(lock_fd)  # the name is on disk before the folder moves there
    os.replace(dest, aside)
    try:
        os.replace(tmp, dest)
    except BaseException:
        if not dest.exists():
            os.replace(aside, dest)
        raise
    return aside


@contextlib.contextmanager
def staged_directory(out: str | Path, prefix: str = ".idkit-", *, force: bool = False,
                     inputs: Iterable[str | Path | None] = ()) -> Iterator[Path]:
    """Build a command's output folder beside ``out``, then rename it into place.

    ``out`` ends up holding either what it held before (on any error, Ctrl-C
    or SIGTERM the staging folder is removed) or exactly the files written in
    the block: an existing folder is never merged into.  An existing
    non-empty ``out`` is refused unless ``force``, which replaces it whole (the
    old folder is moved aside and removed after the new one is in place).
    The swap is crash-safe: an existing ``out`` is exchanged with the new folder in one atomic
    step (``renameat2``), or, where the file system cannot, moved aside under a name recorded
    in the staging lock file, so after a SIGKILL at any point ``out`` holds the old or the new
    folder, and the next run renames a moved-aside previous folder back.  What a killed process
    left (its staging folder) is removed on the next run; a live process's staging folder never
    is: each has a lock file beside it whose ``flock`` the kernel drops only when its owner ends.

    Parameters
    ----------
    out : str or Path
        Destination folder (missing parents are created).
    prefix : str
        Prefix of the staging folder's name (``<prefix><name>.stage-<random>``, unique per call; its
        owner is read from the lock file beside it, never from the name).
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
    _recover_stale(dest.parent, ".idkit-", dest.name)
    tmp = Path(tempfile.mkdtemp(prefix=f"{prefix}{dest.name}.stage-", dir=dest.parent))
    record: dict[str, Any] = {"out": dest.name, "stage": tmp.name, "pid": os.getpid()}
    lock = tmp.with_name(tmp.name + _LOCK_SUFFIX)
    try:
        lock_fd = _owner_lock(lock, record)
    except BaseException:
        os.rmdir(tmp)
        raise
    replaced: Path | None = None
    try:
        try:
            yield tmp
        except OSError as exc:  # a full disk, a quota: one line naming the output, the previous folder kept
            raise _write_error(exc, dest) from None
        mode, dmode = file_mode(), file_mode(directory=True)
        os.chmod(tmp, dmode)
        for f in tmp.rglob("*"):
            os.chmod(f, dmode if f.is_dir() else mode)
        if dest.exists():
            check_output_dir(dest, force=force, inputs=inputs)  # something may have appeared while the work ran
        try:
            replaced = _put_in_place(tmp, dest, lock_fd, record)
        except OSError as exc:  # another run put a folder there meanwhile, or the disk refused
            raise OutputError(f"could not be put in place ({exc.strerror}); nothing replaced",
                              path=str(dest)) from None
    finally:
        if replaced is not None:
            shutil.rmtree(replaced, ignore_errors=True)
        shutil.rmtree(tmp, ignore_errors=True)
        with contextlib.suppress(OSError):
            lock.unlink()
        os.close(lock_fd)
