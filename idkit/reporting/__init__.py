"""Reporting: what a user sees of a study.

* :mod:`idkit.reporting.units`: the unit of every name (states, inputs, outputs, parameters,
  gains, errors, metrics) from the model's declarations (``unit_of``, ``run_units``, ``metric_units``);
* :mod:`idkit.reporting.style`: the rules every figure follows (titles, legends outside the data,
  axis ranges from the data, atomic PNG writes);
* :mod:`idkit.reporting.plots`: closed-loop figures (``plot_runs`` for ``idkit simulate``,
  ``plot_result`` / ``plot_compare`` for notebooks, ``plot_box_envelope`` of a gain box's corners);
* :mod:`idkit.reporting.slices`: 2-D slices of a certificate's condition set (``certify --plots``);
* :mod:`idkit.reporting.study_plots`: identification fit, residuals and estimates, nominal run,
  Monte Carlo histograms and gain samples;
* :mod:`idkit.reporting.tables`: result tables (pandas) with units;
* :mod:`idkit.reporting.report`: the design-study report of ``idkit run`` (Markdown and HTML).
"""
from __future__ import annotations

__all__: list[str] = []
