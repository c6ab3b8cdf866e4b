"""``python -m idkit`` runs the ``idkit`` command."""
from __future__ import annotations

import sys

from idkit.cli.main import main

__all__: list[str] = []

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
