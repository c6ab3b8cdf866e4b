"""Typed exceptions used across idkit.

Every error carries enough context (file, key, column, row) to be printed as a
single line by the command-line interface, which maps each class to an exit code.
"""
from __future__ import annotations

__all__ = [
    "IdkitError",
    "ModelError",
    "DesignError",
    "DataError",
    "UnidentifiableError",
    "SolverError",
    "CertificateError",
    "OutputError",
    "BudgetError",
    "Terminated",
    "FitRejectedError",
    "EXIT_CODES",
]

#: Exit code of each kind of failure (documented in docs/exit_codes.md).
EXIT_CODES: dict[str, int] = {
    "success": 0,
    "refuted, inconclusive or failed check": 1,
    "bad input": 2,
    "unidentifiable parameters": 3,
    "request exceeds the memory budget": 4,
    "fit rejected (identification result fails its acceptance checks)": 5,
    "interrupted (SIGINT)": 130,
    "terminated (SIGTERM)": 143,
}


class IdkitError(Exception):
    """Base class of every idkit error; ``exit_code`` is used by the CLI."""

    exit_code = 1


class ModelError(IdkitError):
    """A model or controller declaration is inconsistent (programming error)."""

    exit_code = 2


class DesignError(IdkitError):
    """A design file (TOML) is malformed: unknown key, wrong type, missing value."""

    exit_code = 2

    def __init__(self, message: str, *, file: str | None = None, key: str | None = None) -> None:
        self.file = file
        self.key = key
        where = ", ".join(p for p in (file and f"file {file}", key and f"key '{key}'") if p)
        super().__init__(f"{where}: {message}" if where else message)


class DataError(IdkitError):
    """A data log (CSV) or result file is malformed (``column``/``row`` in a log, ``key`` in a JSON file)."""

    exit_code = 2

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        column: str | None = None,
        row: int | None = None,
        key: str | None = None,
    ) -> None:
        self.file = file
        self.column = column
        self.row = row
        self.key = key  # a JSON key (result, certificate): named "key", a CSV column "column"
        parts = []
        if file:
            parts.append(f"file {file}")
        if key:
            parts.append(f"key '{key}'")
        if column:
            parts.append(f"column '{column}'")
        if row is not None:
            parts.append(f"row {row}")
        where = ", ".join(parts)
        super().__init__(f"{where}: {message}" if where else message)


class UnidentifiableError(IdkitError):
    """The free parameters cannot be identified from the logged signals."""

    exit_code = 3

    def __init__(self, message: str, combinations: list[list[str]] | None = None) -> None:
        self.combinations = combinations or []
        super().__init__(message)


class SolverError(IdkitError):
    """A numerical solver returned something that fails its independent checks."""

    exit_code = 1


class CertificateError(IdkitError):
    """A certificate does not re-verify (tampered, inconsistent or malformed)."""

    exit_code = 1


class OutputError(IdkitError):
    """An output path cannot be used (exists, not writable, not a folder...); nothing was written."""

    exit_code = 2

    def __init__(self, message: str, *, path: str | None = None, option: str = "--out") -> None:
        self.path = path
        self.option = option
        where = f"{option} {path!r}" if path is not None else option
        super().__init__(f"{where}: {message}")


class BudgetError(IdkitError):
    """A request would need more memory than the budget (``--max-memory``); nothing was run."""

    exit_code = 4


class Terminated(KeyboardInterrupt):
    """Raised in the main thread on SIGTERM so that clean-up runs as for Ctrl-C (exit code 143)."""

    exit_code = 143


class FitRejectedError(IdkitError):
    """An identification result fails its acceptance checks (stationarity, lack of fit,
    declared constraints, finite steps); the message names the reasons (exit code 5: 4 is the
    memory budget's)."""

    exit_code = 5

    def __init__(self, message: str, reasons: list[str] | None = None) -> None:
        self.reasons = reasons or []
        super().__init__(message)
