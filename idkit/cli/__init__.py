"""The command-line layer: ``idkit COMMAND``, one module per command family.

:mod:`~idkit.cli.main` dispatches lazily; :mod:`~idkit.cli.identify`,
:mod:`~idkit.cli.certify`, :mod:`~idkit.cli.simulate`, :mod:`~idkit.cli.run`
and :mod:`~idkit.cli.describe` hold the commands.
"""
from __future__ import annotations

__all__: list[str] = []
