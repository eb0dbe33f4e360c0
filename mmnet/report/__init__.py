"""Reports of finished runs: the paper's tables and figures, from ``results.json`` and ``predictions.pt``.

- :mod:`~mmnet.report.runs`: find the runs under a folder (one run or a sweep) and read their outputs;
- :mod:`~mmnet.report.tables`: accuracy / macro F1 per behavior x model (paper 002's Table I);
- :mod:`~mmnet.report.over_time`: accuracy as a function of interaction time (Fig. 8);
- :mod:`~mmnet.report.plots`: per-category F-score bars (Fig. 9), confusion matrices, accuracy curves;
- :mod:`~mmnet.report.combine`: one model's predictions combined across behaviors;
- :mod:`~mmnet.report.ablation`: a multimodal model's accuracy with each modality removed;
- :mod:`~mmnet.report.job`: ``evaluate(cfg)``, which writes all of these into ``<run_dir>/report/``.
"""
