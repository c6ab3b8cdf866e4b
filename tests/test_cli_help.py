"""Every subcommand's ``--help`` teaches itself: each option described with its default, an example, plain text.

The help is produced in process (``idkit.cli.main.main([cmd, "--help"])``) at a
fixed terminal width, and parsed the way a reader sees it: an option line is a
line indented by two spaces that starts with ``-``; its help text is the rest
of that line or the deeper-indented lines under it.
"""
from __future__ import annotations

import re

import pytest

from idkit.cli.main import COMMANDS, main

SUBCOMMANDS = ["identify", "predict", "certify", "verify", "simulate", "run", "montecarlo", "linearize", "models",
               "describe", "tune", "design-experiment", "compare"]


def _help(cmd: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setenv("COLUMNS", "100")
    with pytest.raises(SystemExit) as exc:
        main([cmd, "--help"])
    assert exc.value.code == 0
    return capsys.readouterr().out


def _options(text: str) -> dict[str, str]:
    """``option invocation -> help text`` of every option line of an argparse help."""
    lines = text.splitlines()
    out: dict[str, str] = {}
    i = 0
    while i < len(lines):
        line = lines[i]
        m = re.match(r"^  (-\S.*?)(?:\s{2,}(\S.*))?$", line)
        if m is None:
            i += 1
            continue
        invocation, helptext = m.group(1), m.group(2) or ""
        i += 1
        while i < len(lines) and re.match(r"^\s{4,}\S", lines[i]) and not re.match(r"^  -", lines[i]):
            helptext += " " + lines[i].strip()
            i += 1
        out[invocation] = helptext.strip()
    return out


def test_every_subcommand_is_covered() -> None:
    assert sorted(SUBCOMMANDS) == sorted(COMMANDS)


@pytest.mark.parametrize("cmd", SUBCOMMANDS)
def test_help_describes_every_option_with_its_default(cmd: str, capsys: pytest.CaptureFixture[str],
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    text = _help(cmd, capsys, monkeypatch)
    opts = _options(text)
    assert any(k.startswith("-h") for k in opts), f"no option lines parsed in:\n{text}"
    for inv, helptext in opts.items():
        assert helptext, f"idkit {cmd}: option {inv!r} has no help text"
        if inv.startswith("-h"):
            continue
        assert "default" in helptext or "required" in helptext, \
            f"idkit {cmd}: option {inv!r} does not state its default: {helptext!r}"
    assert "``" not in text, f"idkit {cmd} --help shows raw reStructuredText"
    example = text.split("example:", 1)
    assert len(example) == 2, f"idkit {cmd} --help has no example epilog"
    assert re.search(rf"^\s+idkit {cmd}\b", example[1], re.M), f"idkit {cmd}: the example does not run idkit {cmd}"


def test_hold_help_states_the_automatic_rule(capsys: pytest.CaptureFixture[str],
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    from idkit.identification import inputs

    opts = _options(_help("identify", capsys, monkeypatch))
    hold = next(v for k, v in opts.items() if k.startswith("--hold"))
    assert "bandlimited" in hold and "foh" in hold and "0.75 Nyquist" in hold
    assert f"{inputs._NYQ_TOL:.0e}".replace("e-0", "e-") in hold  # the threshold choose_hold uses


def test_option_parser_sees_undescribed_options() -> None:
    """The parser of the test is not vacuous: an option without help is found empty."""
    text = "options:\n  -h, --help  show this help message and exit\n  --bare BARE\n  --x X       text\n"
    assert _options(text) == {"-h, --help": "show this help message and exit", "--bare BARE": "", "--x X": "text"}


@pytest.mark.parametrize("flag", ["--version", "-V"])
def test_version(flag: str, capsys: pytest.CaptureFixture[str]) -> None:
    import idkit

    assert main([flag]) == 0
    assert capsys.readouterr().out.strip() == f"idkit {idkit.__version__}"
    assert re.fullmatch(r"\d+\.\d+\.\d+", idkit.__version__)


def test_models_lists_build_options(capsys: pytest.CaptureFixture[str]) -> None:
    import inspect

    from idkit.models.piezo_boucwen import build

    assert main(["models"]) == 0
    out = capsys.readouterr().out
    default = inspect.signature(build).parameters["input"].default
    assert f"input={default} (one of v|u)" in out
    assert "u_max=" in out


def test_missing_input_column_suggests_the_build_option(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "log.csv"
    log.write_text("t,u,x\n" + "".join(f"{k * 0.01:g},{(k % 7) * 0.1:g},{k * 1e-4:g}\n" for k in range(50)))
    assert main(["identify", "--model", "piezo_boucwen", "--data", str(log)]) == 2
    err = capsys.readouterr().err
    assert "--option input=u" in err and "--map" not in err
    assert len(err.strip().splitlines()) == 1


# ------------------------------------------------------------------ nothing written unless asked; units in JSON
ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def _tree(path) -> set[str]:
    return {str(p.relative_to(path)) for p in path.rglob("*")}


def test_identify_and_predict_write_only_with_out(tmp_path, monkeypatch, capsys) -> None:
    from idkit.models import get_model

    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    args = ["identify", "--model", "piezo_boucwen", "--option", "input=u", "--data",
            str(ROOT / "data" / "piezo_multisine.csv"), "--fix", "M=1", "--starts", "1"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "not written" in out and _tree(work) == set()
    # the printed table has a unit column with the declared units
    model = get_model("piezo_boucwen", input="u")
    rows = {ln.split()[0]: ln for ln in out.splitlines() if ln.split() and ln.split()[0] in model.parameters}
    assert "unit" in out.splitlines()[0]
    for p in model.parameters:
        assert f" {p.unit} " in rows[p.name] + " ", rows[p.name]
    res = tmp_path / "r.json"
    assert main(args + ["--out", str(res)]) == 0
    doc = __import__("json").loads(res.read_text())
    assert {n: e["unit"] for n, e in doc["parameters"].items()} == {p.name: p.unit for p in model.parameters}
    capsys.readouterr()
    assert main(["predict", "--model", "piezo_boucwen", "--params", str(res), "--data",
                 str(ROOT / "data" / "piezo_validation.csv")]) == 0
    out = capsys.readouterr().out
    assert "rmse" in out and "not written" in out and _tree(work) == set()


def test_certify_writes_only_with_out(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    before = _tree(ROOT / "design")
    rc = main(["certify", str(ROOT / "design" / "sun2018_blf.toml"), "--no-box", "--no-lmi"])
    assert rc in (0, 1)  # the verdict (002 is refuted), printed
    assert "not written" in capsys.readouterr().out
    assert _tree(ROOT / "design") == before and _tree(tmp_path) == set()
    assert main(["certify", str(ROOT / "design" / "sun2018_blf.toml"), "--no-box", "--no-lmi", "--out",
                 "c.cert.json"]) == rc
    assert _tree(tmp_path) == {"c.cert.json"}


def test_simulate_metrics_carry_the_declared_units(tmp_path, capsys) -> None:
    import json

    from idkit.models import get_model

    main(["simulate", str(ROOT / "design" / "ehs_ibs.toml"), "--out", str(tmp_path / "s"), "--no-plots",
          "--fixed-step"])
    doc = json.loads((tmp_path / "s" / "metrics.json").read_text())
    plant = get_model("ehs_pump")
    run = next(iter(doc["runs"].values()))
    units = run["units"]
    for s in plant.states:
        assert units["state_max_abs"][s.name] == s.unit
    assert units["control_energy"]["u"] == "V^2 s"  # integral of u^2 dt, u in V
    assert units["tracking_rmse"]["e"] == "m"  # e reads the position x1 [m]
    assert all(c["unit"] == "m" for c in run["constraints"])
    header = (tmp_path / "s" / "trajectory.csv").read_text().splitlines()[0]
    assert "[" not in header  # CSV columns stay plain names
