"""The experiment's records, statistics, report and plots (pure Python: no rclpy, no messages).

* :mod:`.records` — :class:`~.records.TrialStore`, the crash-safe, resumable store of one
  record per (trial, strategy): ``records.jsonl`` (full records), ``trials.csv`` (one row
  each, the source of truth for "done") and ``meta.json`` (command, commit, parameters).
* :mod:`.stats` — Wilson intervals, the paired Wilcoxon test of iterations, the IG/plain
  mean-iteration ratio with a paired bootstrap CI, per-strategy summaries.
* :mod:`.plots` — belief evolution, iteration histogram, plan-time distributions (PNG).
* :mod:`.report` — :func:`~.report.write_report` writes ``report.md`` and the plots.

Submodules are imported on demand so that importing the package stays cheap (matplotlib
is only loaded by :mod:`.plots`).
"""

STRATEGIES: tuple[str, ...] = ("single", "regrasp", "regrasp_ig", "regrasp_lookahead")
"""The strategies of the study, in the order tables and plots list them: ``single``, one plain
attempt (the paper's baseline); ``regrasp``, re-plan with the plain cost after each failure;
``regrasp_ig``, re-plan with the information-gain cost; ``regrasp_lookahead``, re-plan after each
failure too, choosing the approach by the expected success of the grasp that follows it
(one step of Bayesian lookahead, docs/planner.md)."""
