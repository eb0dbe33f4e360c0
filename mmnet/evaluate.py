"""``evaluate(cfg)``: every table and figure of a run or sweep, written into ``<run_dir>/report/``.

``python evaluate.py run_dir=DIR`` calls it. Each ``results.json`` names the task family that wrote it
(``task``; runs written before it did are categorization runs), and each family present under
``run_dir`` writes its own files: `mmnet.tasks.categorize.report` (and for class-incremental runs
`mmnet.tasks.categorize.incremental_report`), `mmnet.tasks.segment.report`,
`mmnet.tasks.contents.report`, `mmnet.tasks.sort.report`.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from mmnet.report.runs import newest_run, task_of
from mmnet.tasks.categorize.incremental_report import incremental_report
from mmnet.tasks.categorize.report import LoadTestBatches, categorize_report
from mmnet.tasks.contents.report import contents_report
from mmnet.tasks.segment.report import segment_report
from mmnet.tasks.sort.report import sort_report


def evaluate(cfg: DictConfig, load_batches: LoadTestBatches | None = None) -> dict[str, Path]:
    """Write the report of the run or sweep ``cfg.run_dir`` into ``<run_dir>/report/``.

    Args:
        cfg: ``run_dir`` (a run folder or a sweep of them; None: `mmnet.report.runs.newest_run`, the
            one whose results were written last under ``outputs/`` and ``multirun/``), ``ablation``
            (run the modality ablation of multimodal categorization runs whose checkpoints exist) and
            ``eval.example`` (the test example ``OBJECT/EXEC`` of the categorization runs' Fig. 7;
            null: the first).
        load_batches: ``(run_dir, fold) -> test batches`` for the ablation (default: rebuilt from each
            run's config and data).

    Returns:
        file name -> path of every file written (besides ``evaluate.log``, which gets the log records
        of the reports, as the console does).

    Raises:
        FileNotFoundError: naming ``run_dir`` when it does not exist or holds no ``results.json`` (or,
            without ``run_dir``, when no ``results.json`` lies under ``outputs/`` or ``multirun/``).
    """
    if cfg.run_dir is None:
        root = newest_run()
        print(f"run_dir not given: reporting on the newest results, {root}")
    else:
        root = Path(cfg.run_dir)
    out = root / "report"
    if not root.is_dir():
        raise FileNotFoundError(f"run folder {root} does not exist")
    families = {task_of(p) for p in root.rglob("results.json")}
    reports = {
        "categorize": lambda: categorize_report(
            root, out, cfg.get("ablation", True), load_batches, OmegaConf.select(cfg, "eval.example")
        ),
        "incremental": lambda: incremental_report(root, out),
        "segment": lambda: segment_report(root, out),
        "contents": lambda: contents_report(root, out),
        "sort": lambda: sort_report(root, out),
    }
    if not families:
        raise FileNotFoundError(f"no results.json at or under {root}: is it a finished run or sweep?")
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    with _logged_to(out / "evaluate.log"):
        for family in sorted(families & set(reports)):
            family_written, table = reports[family]()
            written |= family_written
            print(f"{family} runs under {root}\n\n{table}")
    print(f"report: {len(written)} files in {out}")
    return written


@contextmanager
def _logged_to(path: Path) -> Iterator[None]:
    """The log records of the block also into ``path`` (appended), in Hydra's format."""
    handler = logging.FileHandler(path)
    handler.setFormatter(logging.Formatter("[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"))
    root = logging.getLogger()
    root.addHandler(handler)
    try:
        yield
    finally:
        root.removeHandler(handler)
        handler.close()
