"""Bad-input classes of the CSV log reader, each a one-line DataError naming file, column, row."""
from __future__ import annotations

import numpy as np
import pytest

from idkit.identification.logs import parse_mapping, read_log, signal_columns
from idkit.errors import DataError


def _write(tmp_path, text, name="log.csv"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def _good(n=12):
    return "t,u,x\n" + "".join(f"{0.1 * i:.3f},{np.sin(i):.6f},{np.cos(i):.6f}\n" for i in range(n))


def test_reads_good_log(tmp_path):
    log = read_log(_write(tmp_path, _good()), required=["u"])
    assert log.n == 12 and set(log.columns) == {"u", "x"}
    assert log.uniform and abs(log.dt - 0.1) < 1e-12
    np.testing.assert_allclose(log.columns["u"], np.round(np.sin(np.arange(12)), 6))


@pytest.mark.parametrize("mutate, column, row, phrase", [
    (lambda L: L.__setitem__(3, "0.200,,0.5"), "u", 3, "empty cell"),
    (lambda L: L.__setitem__(4, "0.300,nan,0.5"), "u", 4, "not a finite"),
    (lambda L: L.__setitem__(5, "0.400,0.1,abc"), "x", 5, "not a number"),
    (lambda L: L.__setitem__(6, "0.400,0.1,0.2"), "t", 6, "duplicated time"),
    (lambda L: L.__setitem__(6, "0.100,0.1,0.2"), "t", 6, "time decreases"),
])
def test_bad_cells(tmp_path, mutate, column, row, phrase):
    lines = _good().splitlines()
    mutate(lines)
    path = _write(tmp_path, "\n".join(lines) + "\n")
    with pytest.raises(DataError) as ei:
        read_log(path)
    msg = str(ei.value)
    assert "\n" not in msg and path in msg and f"column '{column}'" in msg and f"data row {row}" in msg
    assert f"file line {row + 1}" in msg and phrase in msg


def test_missing_column_and_too_few(tmp_path):
    with pytest.raises(DataError, match="column 'y'.*missing column"):
        read_log(_write(tmp_path, _good()), required=["y"])
    with pytest.raises(DataError, match="too few samples"):
        read_log(_write(tmp_path, _good(5)))
    with pytest.raises(DataError, match="column 'time'"):
        read_log(_write(tmp_path, _good()), time_column="time")


def test_ragged_empty_and_missing_file(tmp_path):
    lines = _good().splitlines()
    lines[2] = "0.1,0.2"
    with pytest.raises(DataError, match="data row 2"):
        read_log(_write(tmp_path, "\n".join(lines)))
    with pytest.raises(DataError, match="empty file"):
        read_log(_write(tmp_path, ""))
    with pytest.raises(DataError, match="not found"):
        read_log(str(tmp_path / "nope.csv"))


def test_mapping(tmp_path):
    log = read_log(_write(tmp_path, _good()))
    m = parse_mapping(["x=y"])
    assert m == {"y": "x"}
    cols = signal_columns(log, ["u", "y"], m)
    np.testing.assert_array_equal(cols["y"], log.columns["x"])
    with pytest.raises(DataError, match="column 'z'"):
        signal_columns(log, ["z"])
    assert signal_columns(log, ["z"], optional=True) == {}
    for bad in (["x"], ["=y"], ["x="]):
        with pytest.raises(DataError):
            parse_mapping(bad)
    with pytest.raises(DataError, match="twice"):
        parse_mapping(["a=y", "b=y"])


_CELLS = ["1.5", "-2", "+.5", "5.", " 7 ", "1e-3", "1E+05", "00012", "nan", "inf", "-Infinity", "True", "1_0",
          "0x1A", "", "1e999", '"3.5"', "1.5.2", "e5", "١", "- 1"]


def _reference(text: str, ncol: int):
    """Independent transcription of the log rules: (values by row, None) or (None, first bad data row)."""
    import csv
    import io
    import math
    import re

    num = re.compile(r"[ \t]*[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?[ \t]*")
    rows = list(csv.reader(io.StringIO(text, newline="")))[1:]
    while rows and not any(c.strip() for c in rows[-1]):
        rows.pop()  # blank lines at the end are allowed
    out = []
    for i, row in enumerate(rows, start=1):
        if len(row) != ncol or not all(num.fullmatch(c) for c in row) or not all(math.isfinite(float(c)) for c in row):
            return None, i
        out.append([float(c) for c in row])
    return out, None


def test_pandas_reader_agrees_with_an_independent_transcription_of_the_rules(tmp_path):
    """Random logs with one odd cell (or none): the same values, or a refusal naming the same data row."""
    rng = np.random.default_rng(22)
    for case in range(300):
        n = int(rng.integers(10, 40))
        rows = [[f"{0.01 * i:.2f}", f"{rng.standard_normal():.6g}", f"{rng.standard_normal() * 1e6:.9e}"]
                for i in range(n)]
        if case % 5:  # four in five get an odd cell
            i, j = int(rng.integers(0, n)), int(rng.integers(1, 3))
            rows[i][j] = _CELLS[int(rng.integers(0, len(_CELLS)))]
        if case % 7 == 0:
            rows.insert(int(rng.integers(1, n)), [""])  # a blank line inside
        end = ["\n", "\r\n"][case % 2]
        text = "t,u,x" + end + end.join(",".join(r) for r in rows) + end + (end if case % 3 == 0 else "")
        path = _write(tmp_path, text)
        ref, bad_row = _reference(text, 3)
        if bad_row is None:
            log = read_log(path, min_samples=1)
            np.testing.assert_array_equal(np.column_stack([log.time, log.columns["u"], log.columns["x"]]), ref)
        else:
            with pytest.raises(DataError) as ei:
                read_log(path, min_samples=1)
            assert f"data row {bad_row} " in str(ei.value) or f"data row {bad_row}:" in str(ei.value), (text, ei.value)
