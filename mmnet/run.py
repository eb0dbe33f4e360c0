"""``train(cfg)``: run the configured task family's cross-validation and write the run's outputs.

``task.name`` picks the family; each family's job (`mmnet.tasks.<family>.job`) supplies its data
preparation and fold body to the one fold loop, `mmnet.tasks.folds.cross_validate`.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from omegaconf import DictConfig

from mmnet.data.problems import DatasetError
from mmnet.tasks.categorize.job import CategorizeJob
from mmnet.tasks.contents.job import ContentsJob
from mmnet.tasks.folds import cross_validate
from mmnet.tasks.segment.job import SegmentJob
from mmnet.tasks.sort.job import SortJob

JOBS = {"categorize": CategorizeJob, "segment": SegmentJob, "contents": ContentsJob, "sort": SortJob}
"""task.name -> the family's job."""


def train(cfg: DictConfig, output_dir: Path | str | None = None) -> dict:
    """Run the configured task's folds, write ``results.json``; returns the results (``{}`` when the model
    has nothing to train on the data, or on the non-zero ranks of a distributed run).

    Raises:
        ValueError: for an unknown ``task.name``.
    """
    if cfg.task.name not in JOBS:
        raise ValueError(f"task.name={cfg.task.name!r}: expected one of {sorted(JOBS)}")
    run_dir = Path(output_dir) if output_dir is not None else Path(cfg.output_dir)
    return cross_validate(JOBS[cfg.task.name](cfg), run_dir)


@contextmanager
def reported_errors() -> Iterator[None]:
    """Bad input ends an entry point with its message alone (every path and what was expected, and the
    hint) and exit status 1, not a traceback; ``HYDRA_FULL_ERROR=1`` keeps the traceback."""
    try:
        yield
    except (DatasetError, FileNotFoundError) as error:
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        print(f"Error: {error}", file=sys.stderr)
        raise SystemExit(1) from None
