"""A generated hostile-input suite over every command: CSV, TOML, JSON, arguments and paths.

Each case builds its inputs in a fresh folder, runs ``idkit.cli.main.main`` in-process
(from an empty working folder) and asserts

* no traceback,
* the documented exit code (docs/exit_codes.md),
* one error line naming the file, key, column, row or option at fault,
* nothing written (the folder tree is unchanged and the working folder stays empty).

The generator crosses kinds of bad input with the places they can enter; about 35
cases spread over the whole set run by default (a few seconds: every case fails
before any fitting, certification or simulation), and all of them under ``-m slow``.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import pytest

from idkit.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT / "design"
DATA = ROOT / "data"
PIEZO = ["--model", "piezo_boucwen", "--option", "input=u"]
BIG = "1" * 5000


@dataclass
class Case:
    """One hostile call: ``build(tmp) -> (argv, substrings the error must name)``."""

    id: str
    build: Callable[[Path], tuple[list[str], list[str]]]
    code: int | tuple[int, ...] = 2
    heavy: bool = False  # does real work before failing (never in the fast sample)
    stdout_phrase: str | None = None  # for documented non-error outcomes (exit 1 "does NOT verify")
    tags: list[str] = field(default_factory=list)


def _good_log(n: int = 40) -> list[str]:
    import math

    return ["t,u,x"] + [f"{0.001 * i:.3f},{math.sin(0.3 * i):.6f},{0.01 * math.cos(0.2 * i):.6f}" for i in range(n)]


def _result_json(values: dict[str, object] | None = None) -> str:
    from idkit.models import get_model

    m = get_model("piezo_boucwen", input="u")
    params = {p.name: {"value": p.nominal, "fixed": True, "std": None, "ci95": None} for p in m.parameters}
    for k, v in (values or {}).items():
        params.setdefault(k, {"fixed": True})["value"] = v
    return json.dumps({"model": "piezo_boucwen", "parameters": params, "info": {"options": {"input": "u"}}})


# ----------------------------------------------------------------------------------------- bad files
def _bad_file(kind: str, fmt: str, tmp: Path) -> Path:
    """A bad input file of ``kind`` for a file format ``fmt`` (toml, json or csv)."""
    p = tmp / f"bad_{kind}.{fmt}"
    if kind == "missing":
        return p
    if kind == "directory":
        p.mkdir()
        return p
    text: str | bytes
    if kind == "empty":
        text = ""
    elif kind == "binary":
        text = b"\x00\xff\xfe\x80garbage\xc3\x28\n"
    elif kind == "bom_garbage":
        text = "\ufeff{{{ this is not " + fmt
    elif kind == "deep":
        text = {"toml": "a = " + "[" * 100_000 + "]" * 100_000 + "\n",
                "json": "[" * 100_000 + "]" * 100_000,
                "csv": "t,u,x\n" + "0," + "9" * 200_000 + ",0\n"}[fmt]
    elif kind == "bigint":
        text = {"toml": f'scenario = "sun2018_blf"\n[simulation]\nt_final = {BIG}\n',
                "json": '{"parameters": {"M": {"value": ' + BIG + '}}}',
                "csv": "t,u,x\n" + "".join(f"{i},{BIG if i == 5 else 0},0\n" for i in range(20))}[fmt]
    elif kind == "nan_token":
        text = {"toml": 'scenario = "sun2018_blf"\n[simulation]\nt_final = nan\n',
                "json": '{"parameters": {"M": {"value": NaN}}, "gain_set": {"box": {"k1": [NaN, 1]}}}',
                "csv": "t,u,x\n" + "".join(f"{i},{'nan' if i == 7 else 0},0\n" for i in range(20))}[fmt]
    elif kind == "wrong_type":
        text = {"toml": "scenario = 5\n", "json": "[1, 2, 3]",
                "csv": "a,b\n" + "1,2\n" * 20}[fmt]
    elif kind == "truncated":
        text = {"toml": 'scenario = "sun2018_blf"\n[simulation\nt_fin', "json": '{"parameters": {"M": {"val',
                "csv": "t,u,x\n0,1"}[fmt]
    else:  # pragma: no cover
        raise ValueError(kind)
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text, encoding="utf-8")
    return p


FILE_KINDS = ["missing", "directory", "empty", "binary", "bom_garbage", "deep", "bigint", "nan_token", "wrong_type",
              "truncated"]


def _file_cases() -> list[Case]:
    cases = []

    def add(place: str, fmt: str, argv: Callable[[Path, str], list[str]], kinds: list[str] = FILE_KINDS,
            code: dict[str, int | tuple[int, ...]] | None = None, heavy: bool = False) -> None:
        for kind in kinds:
            def build(tmp: Path, kind: str = kind, fmt: str = fmt, argv: Callable = argv) -> tuple[list[str], list[str]]:
                bad = str(_bad_file(kind, fmt, tmp))
                return argv(tmp, bad), [bad]
            cases.append(Case(f"file-{place}-{kind}", build, (code or {}).get(kind, 2), heavy=heavy))

    def good_result(tmp: Path) -> str:
        p = tmp / "good_result.json"
        p.write_text(_result_json())
        return str(p)

    def good_log(tmp: Path) -> str:
        p = tmp / "good.csv"
        p.write_text("\n".join(_good_log()) + "\n")
        return str(p)

    toml_kinds = [k for k in FILE_KINDS if k != "nan_token"] + ["nan_token"]
    add("simulate-design", "toml", lambda t, b: ["simulate", b, "--out", str(t / "o"), "--no-plots"], toml_kinds)
    add("certify-design", "toml", lambda t, b: ["certify", b, "--out", str(t / "c.json")], toml_kinds)
    add("run-pipeline", "toml", lambda t, b: ["run", b, "--out", str(t / "o"), "--no-progress"],
        [k for k in toml_kinds if k not in ("bigint", "nan_token", "wrong_type")])
    add("certify-params", "json", lambda t, b: ["certify", str(DESIGN / "sun2018_blf.toml"), "--params", b,
                                                "--out", str(t / "c.json")])
    add("verify-cert", "json", lambda t, b: ["verify", b],
        code={"bigint": (1, 2), "nan_token": 2, "wrong_type": 2})
    add("predict-params", "json", lambda t, b: ["predict", *PIEZO, "--params", b, "--data", good_log(t),
                                                "--out", str(t / "p.json")])
    add("simulate-gains", "json", lambda t, b: ["simulate", str(DESIGN / "sun2018_blf.toml"), "--gains", b,
                                                "--out", str(t / "o"), "--no-plots",
                                                "--set", "simulation.t_final=0.01"],
        [k for k in FILE_KINDS if k not in ("bigint", "nan_token")], heavy=True)
    add("identify-data", "csv", lambda t, b: ["identify", *PIEZO, "--data", b, "--out", str(t / "r.json")])
    add("predict-data", "csv", lambda t, b: ["predict", *PIEZO, "--params", good_result(t), "--data", b,
                                             "--out", str(t / "p.json")])
    return cases


# ----------------------------------------------------------------------------------------- CSV cells
def _csv_cases() -> list[Case]:
    """(id, mutate lines, column, data row): every kind of bad cell, row and header."""
    muts: list[tuple[str, Callable[[list[str]], None], str | None, int | None]] = [
        ("empty-cell", lambda L: L.__setitem__(4, "0.003,,0.1"), "u", 4),
        ("nan", lambda L: L.__setitem__(5, "0.004,nan,0.1"), "u", 5),
        ("inf", lambda L: L.__setitem__(6, "0.005,0.1,-inf"), "x", 6),
        ("underscore", lambda L: L.__setitem__(7, "0.006,1_0,0.1"), "u", 7),
        ("hex", lambda L: L.__setitem__(8, "0.007,0x10,0.1"), "u", 8),
        ("arabic-digits", lambda L: L.__setitem__(9, "0.008,\u0661\u0662,0.1"), "u", 9),
        ("word", lambda L: L.__setitem__(10, "0.009,0.1,abc"), "x", 10),
        ("overflow", lambda L: L.__setitem__(11, "0.010,1e999,0.1"), "u", 11),
        ("last-row", lambda L: L.__setitem__(len(L) - 1, "1.000,0.1,oops"), "x", 40),
        ("ragged", lambda L: L.__setitem__(3, "0.002,0.1"), None, 3),
        ("extra-cell", lambda L: L.__setitem__(3, "0.002,0.1,0.2,0.3"), None, 3),
        ("duplicated-time", lambda L: L.__setitem__(6, "0.004,0.1,0.2"), "t", 6),
        ("decreasing-time", lambda L: L.__setitem__(6, "0.001,0.1,0.2"), "t", 6),
        ("no-time-column", lambda L: L.__setitem__(0, "time,u,x"), "t", None),
        ("duplicated-header", lambda L: L.__setitem__(0, "t,u,u"), "u", None),
        ("huge-cell", lambda L: L.__setitem__(12, "0.011," + "1" * 140_000 + ",0.1"), None, 12),
        ("too-few-rows", lambda L: L.__delitem__(slice(5, None)), None, None),
        ("header-only", lambda L: L.__delitem__(slice(1, None)), None, None),
        ("blank-inside", lambda L: L.__setitem__(20, ""), None, 20),
        ("quote-open", lambda L: L.__setitem__(15, '0.014,"0.1,0.2'), None, None),
    ]
    cases = []
    for name, mut, col, row in muts:
        for cmd in ("identify", "predict"):
            def build(tmp: Path, mut: Callable = mut, col: str | None = col, row: int | None = row,
                      cmd: str = cmd) -> tuple[list[str], list[str]]:
                lines = _good_log()
                mut(lines)
                log = tmp / "log.csv"
                log.write_text("\n".join(lines) + "\n", encoding="utf-8")
                names = [str(log)] + ([f"column '{col}'"] if col else []) + ([f"data row {row}"] if row else [])
                if cmd == "identify":
                    return ["identify", *PIEZO, "--data", str(log), "--out", str(tmp / "r.json")], names
                res = tmp / "res.json"
                res.write_text(_result_json())
                return ["predict", *PIEZO, "--params", str(res), "--data", str(log),
                        "--out", str(tmp / "p.json")], names
            cases.append(Case(f"csv-{cmd}-{name}", build))
    return cases


# ----------------------------------------------------------------------------------------- design values
DESIGNS = {
    "sun2018": "sun2018_blf.toml", "li2020sf": "li2020_piezo_sf.toml", "li2020of": "li2020_piezo_of.toml",
    "do2020c1": "do2020_seat_control1.toml", "do2020c2": "do2020_seat_control2.toml",
    "teleop": "teleop_bnftsmc.toml", "ehs": "ehs_ibs.toml",
}
COMMON = [  # (override, key named)
    ("simulation.dt=1e-300", "simulation.dt"), ("simulation.dt=0", "simulation.dt"),
    ("simulation.dt=-1", "simulation.dt"), ("simulation.dt=abc", "simulation.dt"),
    ("simulation.dt=true", "simulation.dt"), ("simulation.dt=[1e-3]", "simulation.dt"),
    ("simulation.dt=nan", "simulation.dt"), ("simulation.dt=inf", "simulation.dt"),
    ("simulation.dt={a=1}", "simulation.dt"), ("simulation.t_final=0", "simulation.t_final"),
    ("simulation.t_final=-1", "simulation.t_final"), ("simulation.t_final=1e300", "simulation.t_final"),
    (f"simulation.t_final={BIG}", "simulation.t_final"), ("simulation.nope=1", "simulation.nope"),
    ("nope.table=1", "nope"), ("simulation=3", "simulation"), ("=1", "=1"), ("simulation.dt", "simulation.dt"),
    ("simulation.dt=1e-4,", "simulation.dt"),
]
SPECIFIC = {
    "sun2018": [("simulation.transient=-5", "simulation.transient"), ("simulation.transient=30", "simulation.transient"),
                ("fuzzy.centres=[]", "fuzzy.centres"), ("fuzzy.width=0", "fuzzy.width"),
                ("gains.k1=1e308", "gains.k1"), ("plant.tau1=-1", "plant.tau1")],
    "li2020sf": [("simulation.transient=-5", "simulation.transient"), ("simulation.transient=1e9", "simulation.transient"),
                 ("simulation.record_every=0", "simulation.record_every"),
                 ("simulation.record_every=1.5", "simulation.record_every"), ("tde.h=0", "tde.h"),
                 ("plant.n=0.5", "plant.n")],
    "li2020of": [("simulation.transient=-1", "simulation.transient"), ("observer.eps=-1", "observer.eps"),
                 ("tde.extra_h=[-1]", "tde.extra_h")],
    "do2020c1": [("road.seed=-1", "road.seed"), ("road.n_events=1e12", "road.n_events"),
                 ("road.n_events=1000000000000", "road.n_events"), ("table1.Q=[[1e308,0],[0,1e308]]", "table1.Q"),
                 ("fuzzy.centres_e1=[]", "fuzzy.centres_e1"), ("road.horizon=-1", "road.horizon"),
                 ("table1.K_i=[1]", "table1.K_i")],
    "do2020c2": [("road.seed=-3", "road.seed"), ("table1.Q=[[1,2],[3,4]]", "table1.Q"),
                 ("fuzzy.centres_e2=[]", "fuzzy.centres_e2")],
    "teleop": [("simulation.transient=-2", "simulation.transient"), ("simulation.record_every=0", "simulation.record_every"),
               ("rbf.nodes=0", "rbf.nodes"), ("rbf.c=[]", "rbf.c"), ("plant.m_m=[1]", "plant.m_m")],
    "ehs": [("simulation.transient=100", "simulation.transient"), ("simulation.record_every=-1", "simulation.record_every"),
            ("reference.kind=bogus", "reference.kind"), ("simulation.controllers=['x']", "simulation.controllers"),
            ("load.times=[-1]", "load.times")],
}


def _design_cases() -> list[Case]:
    cases = []
    for short, fname in DESIGNS.items():
        items = COMMON + SPECIFIC.get(short, [])
        for i, (ov, key) in enumerate(items):
            def build(tmp: Path, ov: str = ov, key: str = key, fname: str = fname) -> tuple[list[str], list[str]]:
                return ["simulate", str(DESIGN / fname), "--set", ov, "--out", str(tmp / "o"), "--no-plots"], \
                    [str(DESIGN / fname), key]
            cases.append(Case(f"set-simulate-{short}-{i}-{ov[:24]}", build))
        if short in ("sun2018", "li2020sf", "do2020c1", "teleop", "ehs"):
            for ov, key in (items[0], items[9], items[-1]):
                def build_c(tmp: Path, ov: str = ov, key: str = key, fname: str = fname
                            ) -> tuple[list[str], list[str]]:
                    return ["certify", str(DESIGN / fname), "--set", ov, "--out", str(tmp / "c.json")], \
                        [str(DESIGN / fname), key]
                cases.append(Case(f"set-certify-{short}-{ov[:24]}", build_c))
    return cases


# ----------------------------------------------------------------------------------------- arguments and paths
def _arg_cases() -> list[Case]:
    def log(tmp: Path) -> str:
        p = tmp / "good.csv"
        p.write_text("\n".join(_good_log()) + "\n")
        return str(p)

    def res(tmp: Path, **values: object) -> str:
        p = tmp / "res.json"
        p.write_text(_result_json(values))
        return str(p)

    def pipeline(tmp: Path, edit: tuple[str, str] | None = None) -> str:
        text = (DESIGN / "pipeline_ehs.toml").read_text()
        text = text.replace('"ehs_ibs', f'"{DESIGN}/ehs_ibs').replace('"../data/', f'"{DATA}/')
        if edit:
            assert edit[0] in text, edit
            text = text.replace(*edit)
        p = tmp / "pipe.toml"
        p.write_text(text)
        return str(p)

    def huge_input(tmp: Path) -> str:
        lines = _good_log()
        lines[10] = "0.009,1e308,0.0"
        p = tmp / "huge.csv"
        p.write_text("\n".join(lines) + "\n")
        return str(p)

    sun = str(DESIGN / "sun2018_blf.toml")
    a: list[tuple[str, Callable[[Path], tuple[list[str], list[str]]]]] = [
        ("identify-fix-nan", lambda t: (["identify", *PIEZO, "--data", log(t), "--fix", "M=abc",
                                         "--out", str(t / "r.json")], ["--fix", "M=abc"])),
        ("identify-fix-inf", lambda t: (["identify", *PIEZO, "--data", log(t), "--fix", "M=inf",
                                         "--out", str(t / "r.json")], ["--fix", "M=inf"])),
        ("identify-fix-underscore", lambda t: (["identify", *PIEZO, "--data", log(t), "--fix", "M=1_0",
                                                "--out", str(t / "r.json")], ["--fix", "1_0"])),
        ("identify-start-arabic", lambda t: (["identify", *PIEZO, "--data", log(t), "--start", "M=\u0662",
                                              "--out", str(t / "r.json")], ["--start"])),
        ("identify-fix-noeq", lambda t: (["identify", *PIEZO, "--data", log(t), "--fix", "M",
                                          "--out", str(t / "r.json")], ["--fix", "'M'"])),
        ("identify-fix-start", lambda t: (["identify", *PIEZO, "--data", log(t), "--fix", "M=1", "--start", "M=2",
                                           "--out", str(t / "r.json")], ["--fix M", "--start M"])),
        ("identify-fix-free", lambda t: (["identify", *PIEZO, "--data", log(t), "--fix", "M=1", "--free", "M",
                                          "--out", str(t / "r.json")], ["--fix M", "--free M"])),
        ("identify-map-twice", lambda t: (["identify", *PIEZO, "--data", log(t), "--map", "u=u", "--map", "u=x",
                                           "--out", str(t / "r.json")], ["column 'u'"])),
        ("identify-map-noeq", lambda t: (["identify", *PIEZO, "--data", log(t), "--map", "u",
                                          "--out", str(t / "r.json")], ["--map", "'u'"])),
        ("identify-map-signal-twice", lambda t: (["identify", *PIEZO, "--data", log(t), "--map", "a=u", "--map",
                                                  "b=u", "--out", str(t / "r.json")], ["--map", "'u'"])),
        ("identify-option", lambda t: (["identify", "--model", "piezo_boucwen", "--option", "bogus=1", "--data",
                                        log(t), "--out", str(t / "r.json")], ["bogus"])),
        ("identify-option-noeq", lambda t: (["identify", *PIEZO, "--option", "input", "--data", log(t),
                                             "--out", str(t / "r.json")], ["--option", "'input'"])),
        ("identify-model", lambda t: (["identify", "--model", "nope_model", "--data", log(t),
                                       "--out", str(t / "r.json")], ["nope_model"])),
        ("identify-hold", lambda t: (["identify", *PIEZO, "--data", log(t), "--hold", "cubic",
                                      "--out", str(t / "r.json")], ["--hold", "cubic"])),
        ("identify-no-data", lambda t: (["identify", *PIEZO, "--out", str(t / "r.json")], ["--data"])),
        ("identify-unknown-flag", lambda t: (["identify", *PIEZO, "--data", log(t), "--frobnicate",
                                              "--out", str(t / "r.json")], ["--frobnicate"])),
        ("predict-value-true", lambda t: (["predict", *PIEZO, "--params", res(t, M=True), "--data", log(t),
                                           "--out", str(t / "p.json")], ["res.json", "parameters.M.value"])),
        ("predict-value-below", lambda t: (["predict", *PIEZO, "--params", res(t, M=-5), "--data", log(t),
                                            "--out", str(t / "p.json")], ["res.json", "parameters.M.value", "bounds"])),
        ("predict-value-above", lambda t: (["predict", *PIEZO, "--params", res(t, n=50), "--data", log(t),
                                            "--out", str(t / "p.json")], ["res.json", "parameters.n.value", "bounds"])),
        ("predict-value-string", lambda t: (["predict", *PIEZO, "--params", res(t, D="0.1"), "--data", log(t),
                                             "--out", str(t / "p.json")], ["res.json", "parameters.D.value"])),
        ("predict-value-bigint", lambda t: (["predict", *PIEZO, "--params", res(t, D=10**400), "--data", log(t),
                                             "--out", str(t / "p.json")], ["res.json", "parameters.D.value"])),
        ("predict-unknown-parameter", lambda t: (["predict", *PIEZO, "--params", res(t, Q=1.0), "--data", log(t),
                                                  "--out", str(t / "p.json")], ["res.json", "'Q'"])),
        ("predict-input-1e308", lambda t: (["predict", *PIEZO, "--params", res(t), "--data", huge_input(t),
                                            "--out", str(t / "p.json")], ["huge.csv", "not finite"])),
        ("simulate-max-memory", lambda t: (["simulate", sun, "--max-memory", "lots", "--out", str(t / "o")],
                                           ["--max-memory", "lots"])),
        ("simulate-max-memory-zero", lambda t: (["simulate", sun, "--max-memory", "0", "--out", str(t / "o")],
                                                ["--max-memory", "'0'"])),
        ("simulate-unknown-flag", lambda t: (["simulate", sun, "--bogus", "--out", str(t / "o")], ["--bogus"])),
        ("describe-unknown-model", lambda t: (["describe", "nope_model"], ["nope_model"])),
        ("describe-option", lambda t: (["describe", "piezo_boucwen", "--option", "bogus=1"], ["bogus"])),
        ("models-bogus", lambda t: (["models", "--bogus"], ["--bogus"])),
        ("unknown-command", lambda t: (["frobnicate"], ["frobnicate"])),
        ("run-samples-zero", lambda t: (["run", pipeline(t), "--samples", "0", "--out", str(t / "o")],
                                        ["montecarlo.samples"])),
        ("run-samples-word", lambda t: (["run", pipeline(t), "--samples", "many", "--out", str(t / "o")],
                                        ["--samples", "many"])),
        ("run-unknown-key", lambda t: (["run", pipeline(t, ("[report]", "[report]\ncolour = 1")),
                                        "--out", str(t / "o")], ["pipe.toml", "report.colour"])),
        ("run-missing-log", lambda t: (["run", pipeline(t, ("ehs_random.csv", "nope.csv")), "--out", str(t / "o")],
                                       ["nope.csv"])),
        ("run-bad-design-key", lambda t: (["run", pipeline(t), "--set", "design.overrides=['simulation.nope=1']",
                                           "--out", str(t / "o")], ["simulation.nope"])),
        ("run-fix-and-start", lambda t: (["run", pipeline(t), "--set", "identify.fixed={V10=1e-4}",
                                          "--set", "identify.start={V10=2e-4}", "--out", str(t / "o")],
                                         ["identify.start", "V10"])),
        ("run-seed-negative", lambda t: (["run", pipeline(t), "--set", "montecarlo.seed=-1", "--out", str(t / "o")],
                                         ["montecarlo.seed"])),
        ("run-samples-huge", lambda t: (["run", pipeline(t), "--set", "montecarlo.samples=1000000000000",
                                         "--out", str(t / "o")], ["montecarlo.samples"])),
        ("run-processes-zero", lambda t: (["run", pipeline(t), "--set", "montecarlo.processes=0",
                                           "--out", str(t / "o")], ["montecarlo.processes"])),
        ("run-horizon-negative", lambda t: (["run", pipeline(t), "--set", "simulate.t_final=-1",
                                             "--out", str(t / "o")], ["simulate.t_final"])),
        ("run-unknown-free", lambda t: (["run", pipeline(t), "--set", "identify.free=['nope']",
                                         "--out", str(t / "o")], ["identify.free", "'nope'"])),
        ("run-max-memory", lambda t: (["run", pipeline(t), "--max-memory", "1k", "--out", str(t / "o")],
                                      ["memory budget"]), ),
        ("simulate-budget", lambda t: (["simulate", sun, "--max-memory", "1M", "--out", str(t / "o"),
                                        "--set", "simulation.t_final=0.01"], ["memory budget", "run blf"])),
        ("simulate-huge-horizon", lambda t: (["simulate", str(DESIGN / "li2020_piezo_sf.toml"),
                                              "--set", "simulation.t_final=1e6", "--out", str(t / "o")],
                                             ["memory budget", "GiB"])),
    ]
    codes = {"run-max-memory": 4, "simulate-budget": 4, "simulate-huge-horizon": 4}
    heavy = {"run-unknown-free", "run-max-memory", "simulate-budget", "simulate-huge-horizon", "run-fix-and-start", "predict-input-1e308"}
    return [Case(f"arg-{n}", b, codes.get(n, 2), heavy=n in heavy) for n, b in a]


def _path_cases() -> list[Case]:
    sun = str(DESIGN / "sun2018_blf.toml")

    def log(tmp: Path) -> str:
        p = tmp / "good.csv"
        p.write_text("\n".join(_good_log()) + "\n")
        return str(p)

    def res(tmp: Path) -> str:
        p = tmp / "res.json"
        p.write_text(_result_json())
        return str(p)

    def a_file(tmp: Path) -> str:
        p = tmp / "existing.txt"
        p.write_text("keep me\n")
        return str(p)

    def a_dir(tmp: Path, full: bool = False) -> str:
        p = tmp / "existing_dir"
        p.mkdir(exist_ok=True)
        if full:
            (p / "stale.csv").write_text("old\n")
        return str(p)

    def under_file(tmp: Path) -> str:
        return str(Path(a_file(tmp)) / "sub" / "out")

    out_dir_cmds = {
        "simulate": lambda t, o: ["simulate", sun, "--out", o, "--no-plots", "--set", "simulation.t_final=0.01"],
        "run": lambda t, o: ["run", str(DESIGN / "pipeline_ehs.toml"), "--out", o, "--no-progress"],
    }
    out_file_cmds = {
        "certify": lambda t, o: ["certify", sun, "--out", o],
        "identify": lambda t, o: ["identify", *PIEZO, "--data", log(t), "--out", o],
        "predict": lambda t, o: ["predict", *PIEZO, "--params", res(t), "--data", log(t), "--out", o],
        "describe": lambda t, o: ["describe", "piezo_boucwen", "--tsv", o],
    }
    cases = []
    dir_targets: dict[str, Callable[[Path], str]] = {
        "empty": lambda t: "", "blank": lambda t: "  ", "file": a_file, "nonempty": lambda t: a_dir(t, True),
        "under-file": under_file, "cwd": lambda t: ".",
    }
    file_targets: dict[str, Callable[[Path], str]] = {
        "empty": lambda t: "", "dir": a_dir, "under-file": under_file,
    }
    for cmd, argv in out_dir_cmds.items():
        for kind, target in dir_targets.items():
            def build(tmp: Path, argv: Callable = argv, target: Callable = target) -> tuple[list[str], list[str]]:
                o = target(tmp)
                return argv(tmp, o), ["--out", repr(o)]
            cases.append(Case(f"path-{cmd}-out-{kind}", build))
    for cmd, argv in out_file_cmds.items():
        for kind, target in file_targets.items():
            def build(tmp: Path, argv: Callable = argv, target: Callable = target, cmd: str = cmd
                      ) -> tuple[list[str], list[str]]:
                o = target(tmp)
                return argv(tmp, o), ["--tsv" if cmd == "describe" else "--out", repr(o)]
            cases.append(Case(f"path-{cmd}-out-{kind}", build))

    def plots_file(tmp: Path) -> tuple[list[str], list[str]]:
        f = a_file(tmp)
        return ["certify", sun, "--out", str(tmp / "c.json"), "--plots", f], ["--plots", repr(f)]
    cases.append(Case("path-certify-plots-file", plots_file))
    return cases


def _verify_cases() -> list[Case]:
    """Well-formed JSON that is not a valid certificate: documented exit 1 (does not verify) or 2 (malformed)."""
    docs = {"empty-object": "{}", "number": "3", "string": '"cert"', "null": "null",
            "wrong-types": '{"design": 1, "verdict": [], "conditions": 3, "riccati": {}, "gain_set": 2, '
                           '"findings": 1, "integrity": 5}'}
    cases = []
    for name, text in docs.items():
        def build(tmp: Path, text: str = text) -> tuple[list[str], list[str]]:
            p = tmp / "cert.json"
            p.write_text(text)
            return ["verify", str(p)], [str(p)]
        cases.append(Case(f"verify-{name}", build, (1, 2)))
    return cases


ALL = _file_cases() + _csv_cases() + _design_cases() + _arg_cases() + _path_cases() + _verify_cases()
_LIGHT = [c for c in ALL if not c.heavy]
FAST_IDS = {c.id for c in _LIGHT[:: max(1, len(_LIGHT) // 34)]}


def _tree(root: Path) -> dict[str, tuple[int, int]]:
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for n in dirnames + filenames:
            p = Path(dirpath, n)
            st = p.lstat()
            out[str(p.relative_to(root))] = (st.st_size if p.is_file() else -1, int(st.st_mtime_ns))
    return out


def _params() -> list:
    return [pytest.param(c, id=c.id, marks=() if c.id in FAST_IDS else pytest.mark.slow) for c in ALL]


def test_the_suite_is_large_and_covers_every_command():
    assert len(ALL) >= 300 and len({c.id for c in ALL}) == len(ALL)
    commands = {tok for c in ALL for tok in c.id.split("-")} & {
        "identify", "predict", "certify", "verify", "simulate", "run", "describe", "models"}
    assert commands == {"identify", "predict", "certify", "verify", "simulate", "run", "describe", "models"}
    assert 30 <= len(FAST_IDS) <= 40


@pytest.mark.parametrize("case", _params())
def test_hostile_input(case: Case, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture):
    work = tmp_path / "case"
    work.mkdir()
    argv, names = case.build(work)
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    before = _tree(work)
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse usage errors (commands with a plain ArgumentParser)
        rc = exc.code if isinstance(exc.code, int) else 2
    out, err = capsys.readouterr()
    assert "Traceback" not in err and "Traceback" not in out, err[-2000:]
    allowed = case.code if isinstance(case.code, tuple) else (case.code,)
    assert rc in allowed, f"exit {rc}, expected {case.code}; stderr: {err[-600:]}"
    if rc == 1 and case.code != 1 and "does NOT verify" in out:
        message = out
        assert any(n in message for n in names), message  # verify: "<file>: certificate does NOT verify"
    else:
        lines = [ln for ln in err.splitlines() if "error:" in ln]
        assert len(lines) == 1, err
        message = lines[0]
        for n in names:
            assert n in message, f"{n!r} not named in: {message}"
    assert _tree(work) == before, "something was written"
    assert list(cwd.iterdir()) == [], "something was written in the working folder"
    assert not [p for p in work.parent.rglob(".idkit-*")], "a staging folder was left"
