"""``train(cfg)``: run the configured task family's cross-validation and write the run's outputs.

``task.name`` picks the family; each family's job (`mmnet.tasks.<family>.job`) supplies its data
preparation and fold body to the one fold loop, `mmnet.tasks.folds.cross_validate`.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from mmnet.tasks.categorize.job import CategorizeJob
from mmnet.tasks.contents.job import ContentsJob
from mmnet.tasks.folds import cross_validate
from mmnet.tasks.segment.job import SegmentJob

JOBS = {"categorize": CategorizeJob, "segment": SegmentJob, "contents": ContentsJob}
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
