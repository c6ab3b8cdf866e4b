"""Reporting: plots of runs, result tables, and the design-study report."""
from __future__ import annotations

__all__: list[str] = []
