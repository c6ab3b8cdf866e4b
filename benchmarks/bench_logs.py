"""Reading a large CSV log: idkit's validating reader against pandas' C reader and the former readers.

Generates a 1,000,000-row log (t, u, x; about 29 MB) in a temporary folder and times, in the same run,

* ``idkit.identification.logs.read_log``: a byte screen for plain numbers, then pandas' C parser,
  then idkit's checks (finite values, column count, strictly increasing time);
* ``pandas.read_csv(..., dtype=float)`` (C parser, no validation: the fair speed baseline);
* the first reader: every row as a list of strings, then ``float`` per cell.

The block reader with ``numpy.loadtxt`` that ``read_log`` replaced measured 71 MB/s against pandas'
191 MB/s in its own run (README of commit 10dd65e).  Prints seconds, MB/s, the ratio to pandas and
the peak of traced memory of ``read_log`` as a multiple of the file size (traced separately, after
pandas is imported: tracing slows the run it measures).  Figures are noisy on a shared machine; the
ratios are what to compare.
"""
from __future__ import annotations

import csv
import math
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np


def _former(path: Path) -> np.ndarray:
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    data = rows[1:]
    arr = np.empty((len(data), len(rows[0])))
    for i, row in enumerate(data):
        for j, cell in enumerate(row):
            v = float(cell.strip())
            if not math.isfinite(v):
                raise ValueError(f"row {i + 1}")
            arr[i, j] = v
    return arr


def main() -> None:
    import pandas as pd

    from idkit.identification.logs import read_log

    n = 1_000_000
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "log.csv"
        arr = np.column_stack([np.arange(n) * 1e-4, rng.standard_normal(n), rng.standard_normal(n)])
        with open(p, "w") as fh:
            fh.write("t,u,x\n")
            np.savetxt(fh, arr, fmt=["%.4f", "%.8f", "%.8f"], delimiter=",")
        mb = p.stat().st_size / 1e6
        timings = {}
        for name, fn in (("read_log", lambda: read_log(p)), ("pandas", lambda: pd.read_csv(p, dtype=float)),
                         ("first", lambda: _former(p))):
            best = math.inf
            for _ in range(2):
                t0 = time.perf_counter()
                fn()
                best = min(best, time.perf_counter() - t0)
            timings[name] = best
        log = read_log(p)
        ref = pd.read_csv(p, dtype=float)
        agree = bool(np.array_equal(log.columns["u"], ref["u"].to_numpy()))
        tracemalloc.start()
        read_log(p)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    print(f"log: {n} rows, {mb:.1f} MB; values equal to pandas: {agree}")
    for name, s in timings.items():
        print(f"  {name:<9} {s:6.2f} s  {mb / s:6.1f} MB/s  ({s / timings['pandas']:.2f}x pandas)")
    print(f"  read_log peak traced memory {peak / 1e6:.1f} MB = {peak / (mb * 1e6):.2f}x the file (target <= 5x); "
          f"{timings['first'] / timings['read_log']:.1f}x faster than the first reader")


if __name__ == "__main__":
    main()
