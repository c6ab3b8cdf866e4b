"""How results show in a notebook and at the prompt: a one-line ``__repr__`` and an HTML ``_repr_html_``.

Every result type of idkit (identification report, prediction, simulation result(s), certificate,
Monte Carlo study, pipeline run) builds its representations from the three functions here, so
that they look alike and never dump CasADi expressions: :func:`short_repr` gives
``<Kind fact, fact, ...>``, :func:`result_html` a title, the plain-text summary and a table
(a :class:`pandas.DataFrame`, shortened when long).  Everything printed from a file is escaped.
"""
from __future__ import annotations

import html
from typing import Any, Sequence

__all__ = ["short_repr", "result_html", "clip"]

_MAX_ROWS = 30  # rows of a table shown in a notebook (the rest: .to_pandas())


def clip(text: Any, n: int = 60) -> str:
    """``str(text)`` on one line, control characters escaped, cut to ``n`` characters.

    Parameters
    ----------
    text : any
        What to show (a label, a file name, a verdict).
    n : int
        Longest result.
    """
    s = str(text)
    s = "".join(c if c.isprintable() else repr(c)[1:-1] for c in s)
    return s if len(s) <= n else s[: n - 3] + "..."


def short_repr(kind: str, facts: Sequence[Any]) -> str:
    """``<kind fact1, fact2, ...>``: one line, the facts clipped, empty ones left out.

    Parameters
    ----------
    kind : str
        The class name.
    facts : sequence
        Short facts (model name, verdict, number of runs, ...).
    """
    body = ", ".join(clip(f) for f in facts if f not in (None, ""))
    return f"<{kind} {body}>" if body else f"<{kind}>"


def _table_html(table: Any) -> str:
    if table is None:
        return ""
    n = len(table)
    shown = table.head(_MAX_ROWS) if n > _MAX_ROWS else table
    out = shown.to_html(border=0, na_rep="", float_format=lambda v: f"{v:.6g}", escape=True)
    if n > _MAX_ROWS:
        out += f"<p><small>{_MAX_ROWS} of {n} rows shown; all of them: <code>.to_pandas()</code></small></p>"
    return out


def result_html(title: str, summary: str, table: Any = None, note: str = "") -> str:
    """HTML for a notebook: the title in bold, the summary as preformatted text, then the table.

    Parameters
    ----------
    title : str
        First line (e.g. ``IdentificationReport: piezo_boucwen``).
    summary : str
        The result's ``.summary()`` text.
    table : pandas.DataFrame, optional
        The result's ``.to_pandas()`` (or a part of it); at most 30 rows are shown.
    note : str
        A last line in small print (e.g. where the full data is).
    """
    parts = [f"<div class=\"idkit-result\"><p><b>{html.escape(clip(title, 120))}</b></p>",
             f"<pre>{html.escape(summary)}</pre>" if summary else "",
             _table_html(table),
             f"<p><small>{html.escape(note)}</small></p>" if note else "", "</div>"]
    return "".join(parts)
