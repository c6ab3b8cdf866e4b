"""Reading a text data file (design, result, certificate) with every failure as one line.

Design files and JSON files are read the same way: at most a size cap, an optional UTF-8
byte-order mark dropped, strict UTF-8; each way the read can fail becomes the caller's error
class naming the file.
"""
from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Type

from idkit.errors import IdkitError

__all__ = ["read_text_capped", "refuse_special_file"]


def refuse_special_file(path: str | Path, error: Type[IdkitError], what: str) -> None:
    """Refuse a FIFO, device or socket (it could block forever or never end, e.g. a named pipe, ``/dev/zero``).

    A missing file or a folder is left to the caller's own message.

    Parameters
    ----------
    path : str or Path
        The file named by the user.
    error : type
        The :class:`~idkit.errors.IdkitError` subclass to raise (it takes ``file=``).
    what : str
        What the file should be, for the message ("CSV log", "design file"...).

    Raises
    ------
    IdkitError
        Of class ``error``, naming the file and what it is.
    """
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return
    kind = ("a named pipe (FIFO)" if stat.S_ISFIFO(mode) else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
            else "a socket" if stat.S_ISSOCK(mode) else "not a regular file")
    raise error(f"is {kind}, not a {what} (idkit reads regular files only)", file=str(path))


def read_text_capped(path: str | Path, cap: int, error: Type[IdkitError], what: str) -> str:
    """The text of ``path``, read as UTF-8 (a byte-order mark is accepted).

    Parameters
    ----------
    path : str or Path
        The file.
    cap : int
        Largest size in bytes; a larger file is refused without reading it whole.
    error : type
        The :class:`~idkit.errors.IdkitError` subclass to raise (it takes ``file=``).
    what : str
        What the file should be, for the messages ("design file", "certificate"...).

    Raises
    ------
    IdkitError
        Of class ``error``: missing, a directory, unreadable, too large, not UTF-8.
    """
    p = str(path)
    refuse_special_file(p, error, what)
    try:
        with open(p, "rb") as fh:
            raw = fh.read(cap + 1)
    except FileNotFoundError:
        raise error("file not found", file=p) from None
    except IsADirectoryError:
        raise error(f"is a directory, not a {what}", file=p) from None
    except PermissionError:
        raise error("permission denied (cannot read)", file=p) from None
    except OSError as exc:
        raise error(f"cannot read: {exc.strerror or exc}", file=p) from None
    if len(raw) > cap:
        raise error(f"larger than {cap // 2**20} MiB; not a {what}", file=p)
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"not UTF-8 text (byte {exc.start}); not a {what}", file=p) from None
