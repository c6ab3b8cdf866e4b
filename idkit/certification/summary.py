"""The text ``idkit certify`` and ``idkit verify`` print for a certificate, every string escaped.

A certificate is a file: anything in it (an ``idkit_version``, a condition id, a finding, a file
name) may hold a newline, an ANSI escape or a bidirectional override meant to forge a line of
output.  :func:`printable` escapes them; :func:`certificate_summary` and :func:`verdict_line` use
it for every string they take from a certificate.  The verdict line says what was proved: for the
named design file, or "for a modified design" (each deviation listed, :func:`deviation_lines`), and
under which assumptions (``assumptions``, stated on the verdict line itself).
"""
from __future__ import annotations

from typing import Any, Mapping

from idkit.text import printable

__all__ = ["printable", "shown", "verdict_line", "deviation_lines", "certificate_summary",
           "MODIFIED", "SHOWN_CHARS"]

#: The words of a verdict line for a design that differs from its named design file.
MODIFIED = "for a modified design"

#: At most this many characters of one string from a certificate are printed (the rest is counted).
SHOWN_CHARS = 400


def shown(text: Any, limit: int = SHOWN_CHARS) -> str:
    """:func:`printable`, cut after ``limit`` characters with the number left out (a 100,000-character name
    in a certificate prints one short line).

    Parameters
    ----------
    text : any
        What to print.
    limit : int
        Characters kept.
    """
    s = printable(text)
    return s if len(s) <= limit else f"{s[:limit]}... ({len(s) - limit} more characters)"


def _value(v: Any) -> str:
    return "(not set)" if v is None else shown(repr(v) if isinstance(v, str) else v)


def _changes(cert: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    dev = cert.get("deviations")
    return list(dev.get("changes") or []) if isinstance(dev, Mapping) else []


def deviation_lines(cert: Mapping[str, Any], indent: str = "  ") -> list[str]:
    """One line per value of the certified design that differs from its named design file.

    Parameters
    ----------
    cert : mapping
        The certificate.
    indent : str
        Prefix of each line.
    """
    dev = cert.get("deviations")
    if not isinstance(dev, Mapping):
        return []
    name = shown(dev.get("design_file"))
    return [f"{indent}modified: {shown(c.get('key'))} = {_value(c.get('certified'))} "
            f"({name}: {_value(c.get('design_file'))})" for c in _changes(cert) if isinstance(c, Mapping)]


def verdict_line(cert: Mapping[str, Any], prefix: str = "", compared: bool = True) -> str:
    """``design X (FILE): CERTIFIED [for a modified design (...)] [with the identified 95 % ranges ...] [under ...]``.

    Parameters
    ----------
    cert : mapping
        The certificate.
    prefix : str
        Text before the line (e.g. ``"cert.json: certificate verifies: "``).
    compared : bool
        False when the recorded deviations were not compared with the design file (``idkit verify``
        without ``--design``): the line then says so instead of naming FILE as the design certified.
    """
    dev = cert.get("deviations")
    where = ""
    if isinstance(dev, Mapping):
        name = shown(dev.get("design_file"))
        where = f" ({name})" if compared else f" (recorded against {name}, not compared here)"
    line = f"{prefix}design {shown(cert.get('design'))}{where}: {shown(cert.get('verdict')).upper()}"
    n = len(_changes(cert))
    if n:
        line += f" {MODIFIED} ({n} value{'' if n == 1 else 's'} differ{'s' if n == 1 else ''} from the design file, "
        line += "listed as 'modified:')"
    elif not isinstance(dev, Mapping):
        line += " (not compared with a design file: none was recorded)"
    ident = cert.get("identified")
    if isinstance(ident, Mapping) and ident:  # a result's intervals, not the design's (or the paper's) values
        line += (f" with the identified 95 % ranges of {shown(', '.join(str(k) for k in ident))} (--params, not the "
                 f"design's own values)")
    k = len(cert.get("assumptions") or [])
    if k:
        line += f" under {k} assumption{'' if k == 1 else 's'}: " + "; ".join(
            shown(a, 4 * SHOWN_CHARS) for a in cert.get("assumptions") or [])
    return line


def _condition_lines(cert: Mapping[str, Any]) -> list[str]:
    lines = []
    for c in cert["conditions"]:
        mark = {True: "ok  ", False: "FAIL", None: "??  "}[c["holds"]]
        val = c["value"]
        head = f"  [{mark}] {shown(c['id'])}: {shown(c['expression'])}"
        lines.append(f"{head}  (margin {val:.6g})" if isinstance(val, float) else head)
    for r in cert["riccati"]:
        res = r.get("residual")
        lines.append(f"  riccati {shown(r['equation'])}: exists={r['solution_exists']} "
                     f"P>0={r['positive_definite']} stabilizing={r['stabilizing']} "
                     f"residual={res if res is None else format(res, '.3g')}")
    return lines


def _box_lines(cert: Mapping[str, Any]) -> list[str]:
    gs = cert["gain_set"]
    lines = []
    if gs.get("box"):
        box = ", ".join(f"{shown(g)} in [{lo:.6g}, {hi:.6g}]" for g, (lo, hi) in gs["box"].items())
        lines.append(f"  gain box ({'verified' if gs['verified'] else 'NOT verified'}): {box}")
        for f in gs.get("faces") or []:
            lines.append(f"    {shown(f['gain'])} {shown(f['side'])} face: {shown(f['bound_by'])}"
                         + (f" {shown(f['condition'])}" if f.get("condition") else "")
                         + f" ({shown(f.get('note', ''), 4 * SHOWN_CHARS)})")
    elif gs.get("reason"):
        lines.append(f"  gain box: none ({shown(gs['reason'])})")
    return lines


def certificate_summary(cert: Mapping[str, Any], out: str | None) -> str:
    """What ``idkit certify`` prints: the verdict line (with the assumptions), deviations, claims, box, findings.

    Parameters
    ----------
    cert : mapping
        The certificate.
    out : str or None
        Where it was written (None: not written).
    """
    lines = [verdict_line(cert)] + deviation_lines(cert)  # the assumptions are on the verdict line
    lines += _condition_lines(cert) + _box_lines(cert)
    lines += [f"  - {shown(f, 4 * SHOWN_CHARS)}" for f in cert["findings"][:12]]
    lines.append(f"  certificate written to {printable(out)}" if out else
                 "  certificate not written (give --out FILE.cert.json)")
    return "\n".join(lines)
