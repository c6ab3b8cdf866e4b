"""idkit.progress: tqdm bars on a terminal, at most eleven lines in a log, nothing when disabled."""
from __future__ import annotations

import io

from idkit.progress import Progress, iterate


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_log_gets_a_line_per_tenth():
    buf = io.StringIO()
    with Progress(1000, "fit", stream=buf) as bar:
        for _ in range(1000):
            bar.update(1)
        bar.update(5)  # never past the total
    lines = buf.getvalue().splitlines()
    assert "\r" not in buf.getvalue() and len(lines) == 11
    assert [ln.split("] ")[1].split(" ")[0] for ln in lines] == [f"{100 * k}/1000" for k in range(11)]
    assert all(ln.startswith("fit [") for ln in lines) and bar.done == 1000


def test_terminal_bar_is_redrawn_in_place_and_ends_its_line():
    buf = _Tty()
    assert list(iterate(range(7), "tune", stream=buf)) == list(range(7))
    out = buf.getvalue()
    assert "\r" in out and out.endswith("\n") and "7/7" in out.rsplit("\r", 1)[-1]


def test_disabled_writes_nothing():
    for stream in (io.StringIO(), _Tty()):
        with Progress(3, "x", stream=stream, enabled=False) as bar:
            bar.update(3)
        assert stream.getvalue() == ""
