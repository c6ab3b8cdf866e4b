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


def test_help_on_a_full_stdout_is_a_one_line_error_not_a_silent_exit_0():
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    for cmd in (["describe", "--help"], ["simulate", "--help"]):
        with open("/dev/full", "w") as full:
            p = subprocess.run([sys.executable, "-m", "idkit", *cmd], stdout=full, stderr=subprocess.PIPE,
                               text=True, cwd=root, timeout=120)
        assert p.returncode == 2, (cmd, p.stderr)
        assert len(p.stderr.strip().splitlines()) == 1 and "No space left" in p.stderr
    ok = subprocess.run([sys.executable, "-m", "idkit", "describe", "--help"], capture_output=True, text=True,
                        cwd=root, timeout=120)
    assert ok.returncode == 0 and ok.stdout.startswith("usage: idkit describe")
