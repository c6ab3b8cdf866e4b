"""Messages printed from files stay one line and printable (a file name or value cannot forge output)."""
from __future__ import annotations

from idkit.text import one_line, printable


def test_printable_escapes_controls_and_bidi_overrides():
    assert printable("ok") == "ok"
    assert printable("a\nOK: all certified") == "a\\nOK: all certified"
    assert printable("\x1b[32mgreen") == "\\x1b[32mgreen"
    assert printable("x\u202ey") == "x\\u202ey"


def test_one_line_joins_lines_and_escapes_the_rest():
    assert one_line("first\nsecond") == "first second"
    assert one_line("tab\there\x07") == "tab\\there\\x07"


def test_cli_error_naming_a_hostile_file_name_is_one_printable_line(capsys, tmp_path):
    from idkit.cli.main import main

    bad = str(tmp_path / "plant\x1b[2J\nOK: fit accepted.py")
    code = main(["identify", "--model", bad, "--data", str(tmp_path / "log.csv")])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1, err
    assert "\x1b" not in err and "\\x1b[2J" in err
