"""Task families, each a package: ``categorize``, ``segment``, ``contents``.

A family holds its LightningModule (``task.py``, a `mmnet.tasks.base.BaseTask`), its job (``job.py``: the
data preparation and fold body that `mmnet.tasks.folds.cross_validate` runs) and its report
(``report.py``). Families never import each other.
"""
