"""Text printed from files and messages: control characters escaped, always one line where one is promised."""
from __future__ import annotations

from typing import Any

__all__ = ["printable", "one_line"]


def printable(text: Any) -> str:
    """``str(text)`` with every non-printable character (control, format, line/paragraph separator) escaped.

    Parameters
    ----------
    text : any
        What to print.

    Returns
    -------
    str
        One line: a newline becomes ``\\n``, ESC ``\\x1b``, U+202E ``\\u202e``.
    """
    s = str(text)
    if s.isprintable():
        return s
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in s)


def one_line(message: Any) -> str:
    """An error message on one line: its own line breaks become spaces, any other control character is escaped.

    Parameters
    ----------
    message : any
        The message (an exception's text, which may quote a file's content).

    Returns
    -------
    str
        The message, printable and without line breaks.
    """
    return printable(" ".join(str(message).splitlines()))
