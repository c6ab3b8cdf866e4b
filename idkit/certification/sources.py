"""What a certificate was derived from, beyond its embedded design: user files by content, deviations.

* :func:`user_file_paths` / :func:`user_file_hashes`: the user files (plant or scenario code, a
  result, a CSV) an embedded design names, and the SHA-256 of their bytes (``user_file_sha256``);
* :func:`design_deviations`: every value of a certified design that differs from the design
  file it names (``--set`` overrides), recorded as ``deviations`` and printed by ``idkit certify``
  and ``idkit verify`` ("certified for a modified design");
* :func:`check_deviations`: the stored record's shape, and that it agrees with the embedded design.

A lower module: :mod:`idkit.certification.certify` and :mod:`idkit.certification.verify` both
import it, it imports neither.
"""
from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any, Mapping

from idkit.errors import DataError

__all__ = ["user_file_paths", "user_file_hashes", "design_deviations", "check_deviations", "flatten_design",
           "NOT_IN_FILE"]

#: The ``design_file`` value of a deviation whose key the design file does not set.
NOT_IN_FILE = None

_PATH_KEYS = ("model", "params", "file", "scenario", "path")


def user_file_paths(data: Any) -> list[tuple[str, str]]:
    """``(where, value)`` of every user file an embedded design names (``where`` as ``design_data.plant.model``).

    A generic plant model that is not built in, and every string value that looks like a path
    (``.py``, a path separator) under a key that names a file; ``design_file`` (for messages only,
    never read) is left out.

    Parameters
    ----------
    data : object
        The embedded design (``design_data``).
    """
    from idkit.models import MODELS
    from idkit.userfiles import looks_like_path

    out: list[tuple[str, str]] = []
    stack: list[tuple[Any, str]] = [(data, "design_data")]
    while stack:
        v, where = stack.pop()
        if isinstance(v, dict):
            stack.extend((x, f"{where}.{k}") for k, x in v.items())
        elif isinstance(v, list):
            stack.extend((x, f"{where}[{i}]") for i, x in enumerate(v))
        elif isinstance(v, str) and v:
            key = where.rsplit(".", 1)[-1]
            if key == "design_file":  # the certifying design file's name, for messages only (never read)
                continue
            code = where == "design_data.plant.model" and v not in MODELS
            if code or (key in _PATH_KEYS and (looks_like_path(v) or v.endswith((".py", ".json", ".csv", ".toml")))) \
                    or v.strip().endswith(".py") or ".py:" in v:
                out.append((where, v))
    return sorted(out)


def user_file_hashes(data: Any) -> dict[str, str]:
    """``where -> sha256`` of the bytes of each user file the design names (:func:`user_file_paths`) that exists.

    Recorded by ``certify`` (``user_file_sha256``): a design copied or moved elsewhere is compared
    by these contents, not by its absolute paths.

    Parameters
    ----------
    data : object
        The embedded design (``design_data``).
    """
    from idkit.userfiles import split_spec

    out: dict[str, str] = {}
    for where, v in user_file_paths(data):
        path = Path(split_spec(v)[0])
        try:
            if path.is_file():
                out[where] = hashlib.sha256(path.read_bytes()).hexdigest()
        except OSError:
            continue
    return out


def flatten_design(data: Any, prefix: str = "") -> dict[str, Any]:
    """``{"table.key": value}`` of canonical design data; lists are values, empty tables hold none.

    Parameters
    ----------
    data : object
        Canonical design data (``design_to_dict``, JSON-ready).
    prefix : str
        Key prefix (used by the recursion).
    """
    if isinstance(data, Mapping):
        out: dict[str, Any] = {}
        for k, v in data.items():
            out.update(flatten_design(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: data} if prefix else {}


def design_deviations(file_data: Mapping[str, Any], certified: Mapping[str, Any], design_file: str
                      ) -> dict[str, Any]:
    """Every value of the certified design that differs from the design file's own (validated) data.

    Parameters
    ----------
    file_data : mapping
        Canonical data of the design file as it is (no ``--set``).
    certified : mapping
        Canonical data of the design that was certified (with the overrides).
    design_file : str
        The design file's name as the user gave it.

    Returns
    -------
    dict
        ``{"design_file": name, "changes": [{"key", "design_file", "certified"}]}``, keys in order;
        ``design_file`` of a change is None (:data:`NOT_IN_FILE`) when the file does not set that key.
        ``design_file`` (a scenario's record of its own file name) is left out.
    """
    from idkit.jsonio import to_jsonable

    a = flatten_design(to_jsonable({k: v for k, v in file_data.items() if k != "design_file"}))
    b = flatten_design(to_jsonable({k: v for k, v in certified.items() if k != "design_file"}))
    changes = [{"key": k, "design_file": a.get(k, NOT_IN_FILE), "certified": b.get(k, NOT_IN_FILE)}
               for k in sorted(set(a) | set(b)) if a.get(k, NOT_IN_FILE) != b.get(k, NOT_IN_FILE)]
    return {"design_file": str(design_file), "changes": changes}


def check_deviations(record: Any, design_data: Any, source: str | None = None) -> list[str]:
    """Problems of a stored ``deviations`` record against the embedded design (empty: consistent).

    Parameters
    ----------
    record : object
        The stored ``deviations`` (None: not recorded).
    design_data : object
        The embedded design (``design_data``).
    source : str, optional
        File name for the message.

    Raises
    ------
    DataError
        Not ``{"design_file": text, "changes": [{"key", "design_file", "certified"}, ...]}`` (exit 2).
    """
    from idkit.jsonio import to_jsonable

    if record is None:
        return []
    bad = DataError("malformed certificate: 'deviations' must be {design_file: text, changes: [{key, design_file, "
                    "certified}]} or null", file=source)
    if not (isinstance(record, dict) and sorted(record) == ["changes", "design_file"]
            and isinstance(record["design_file"], str) and isinstance(record["changes"], list)):
        raise bad
    flat = flatten_design(to_jsonable({k: v for k, v in (design_data or {}).items() if k != "design_file"}))
    problems, keys = [], []
    for ch in record["changes"]:
        if not (isinstance(ch, dict) and sorted(ch) == ["certified", "design_file", "key"]
                and isinstance(ch["key"], str)):
            raise bad
        keys.append(ch["key"])
        if ch["design_file"] == ch["certified"]:
            problems.append(f"deviations: {ch['key']!r} is listed as changed but has the design file's value")
        elif flat.get(ch["key"], NOT_IN_FILE) != ch["certified"]:
            problems.append(f"deviations: {ch['key']!r} is not the embedded design's value")
    if keys != sorted(set(keys)):
        problems.append("deviations: keys repeated or not in order")
    return problems
