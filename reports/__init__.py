"""Reports of a ``gps-train`` run: what is measured and drawn after (and during) training.

An experiment names its reports in YAML by their config node (``evaluation:`` held-out
success, ``rolling:`` SUPERball rolling, ``returns:`` episode returns; ``analysis:
energy_passive``); every run also gets the ``trajectory`` report (the closed-loop rollout,
task metrics, phase/control/cost plots, video). :func:`reports_for` returns the reports a
config names, in a fixed order; each is a :class:`Report` with three hooks that ``gps-train``
calls: ``callback`` (the learning curve during training), ``after_training`` and
``evaluate`` (``mode=eval``). Reports read what the algorithm declares (its
``progress_unit``, ``summary()``, ``plot_data()``, ``predict``), never its name.
"""

from __future__ import annotations

from gpslab.reports.base import REPORTS, Report, RunContext, reports_for

__all__ = ["REPORTS", "Report", "RunContext", "reports_for"]
