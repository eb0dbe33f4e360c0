"""Report building blocks, dataset- and task-free: finding runs and reading their outputs, tables and plots.

- :mod:`~mmnet.report.runs`: find the runs under a folder (one run or a sweep) and read their outputs;
- :mod:`~mmnet.report.tables`: accuracy / macro F1 per behavior x model (paper 002's Table I);
- :mod:`~mmnet.report.over_time`: accuracy as a function of interaction time (Fig. 8);
- :mod:`~mmnet.report.plots`: per-category F-score bars (Fig. 9), confusion matrices, timelines, curves;
- :mod:`~mmnet.report.combine`: one model's predictions combined across behaviors.

Each task family's report (``mmnet/tasks/<family>/report.py``) assembles them; `mmnet.evaluate` runs
the families' reports of a run or sweep.
"""
