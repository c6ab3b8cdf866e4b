"""Progress bars of long operations (Monte Carlo, multi-start fits, tuning, experiment design), drawn by tqdm.

One hook for every stage::

    from idkit.progress import Progress, iterate

    with Progress(len(starts), "multi-start", enabled=show) as bar:
        for s in starts:
            ...
            bar.update(1)

    for item in iterate(items, "tune"):       # or wrap an iterable
        ...

On a terminal the bar is tqdm's (redrawn in place, with rate and time left); on a file or a pipe
(a CI log, a notebook's captured stderr) a line is written at each tenth, formatted by tqdm, so
a log holds at most eleven lines per operation and no carriage returns.  ``enabled=False``
writes nothing.  The bar goes to stderr unless another stream is given; stdout stays for results.
"""
from __future__ import annotations

import sys
import time
from typing import Any, Iterable, Iterator, TextIO, TypeVar

__all__ = ["Progress", "iterate"]

T = TypeVar("T")
_FORMAT = "{desc} [{bar:30}] {n_fmt}/{total_fmt} {elapsed}<{remaining}"


class Progress:
    """A progress bar over ``total`` items (tqdm on a terminal, a line per tenth elsewhere).

    Parameters
    ----------
    total : int
        Number of items (at least 1 is shown).
    label : str
        Text before the bar.
    stream : file, optional
        Where to write (default ``sys.stderr``).
    enabled : bool
        False: write nothing.
    """

    def __init__(self, total: int, label: str = "", stream: TextIO | None = None, enabled: bool = True) -> None:
        self.total = max(int(total), 1)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.done = 0
        self._t0 = time.perf_counter()
        self._last_tenth = -1
        self._bar: Any = None
        if enabled and bool(getattr(self.stream, "isatty", lambda: False)()):
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, desc=label, file=self.stream, bar_format=_FORMAT, ascii=" #",
                             leave=True)
        else:
            self._line()

    def _line(self) -> None:
        """A line at each new tenth (not a terminal)."""
        if not self.enabled:
            return
        tenth = (10 * self.done) // self.total
        if tenth == self._last_tenth:
            return
        self._last_tenth = tenth
        from tqdm import tqdm

        meter = tqdm.format_meter(self.done, self.total, time.perf_counter() - self._t0, prefix=self.label,
                                  bar_format=_FORMAT, ascii=" #", ncols=80)
        self.stream.write(meter + "\n")
        self.stream.flush()

    def update(self, k: int = 1) -> None:
        """Advance by ``k`` items (never past ``total``).

        Parameters
        ----------
        k : int
            Items done since the last call.
        """
        k = max(0, min(int(k), self.total - self.done))
        self.done += k
        if self._bar is not None:
            self._bar.update(k)
            if self.done >= self.total:  # finished: the bar keeps its line, the next output starts below
                self.close()
        else:
            self._line()

    def close(self) -> None:
        """End the bar (the terminal bar is left on its line)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def iterate(items: Iterable[T], label: str = "", *, total: int | None = None, stream: TextIO | None = None,
            enabled: bool = True) -> Iterator[T]:
    """Yield ``items`` while a :class:`Progress` bar counts them.

    Parameters
    ----------
    items : iterable
        What to go through.
    label : str
        Text before the bar.
    total : int, optional
        Number of items (default: ``len(items)``).
    stream : file, optional
        Where to write (default stderr).
    enabled : bool
        False: no bar.
    """
    n = total if total is not None else len(items)  # type: ignore[arg-type]
    with Progress(n, label, stream, enabled) as bar:
        for item in items:
            yield item
            bar.update(1)
