"""``train(cfg)``: run the configured task family's cross-validation and write the run's outputs.

``task.name`` picks the family; each family's job (`mmnet.tasks.<family>.job`) supplies its data
preparation and fold body to the one fold loop, `mmnet.tasks.folds.cross_validate`.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from mmnet.config import unknown_keys
from mmnet.errors import ConfigError
from mmnet.tasks.allocator import reuse_freed_memory
from mmnet.tasks.categorize.incremental import IncrementalJob
from mmnet.tasks.categorize.job import CategorizeJob
from mmnet.tasks.contents.job import ContentsJob
from mmnet.tasks.folds import cross_validate
from mmnet.tasks.segment.job import SegmentJob
from mmnet.tasks.sort.job import SortJob
from mmnet.tasks.trainer import EARLY_STOPPING_NEEDS_VALIDATION

JOBS = {
    "categorize": CategorizeJob,
    "incremental": IncrementalJob,
    "segment": SegmentJob,
    "contents": ContentsJob,
    "sort": SortJob,
}
"""task.name -> the family's job."""

MAX_FOLD_WORKERS = 5
"""Folds at once when ``parallel_folds`` is null: the object folds of the main protocol; more processes
would each hold a copy of the model for no fold to run."""


def parallel_jobs() -> int | None:
    """How many jobs of this Hydra multirun run at once on this machine: the joblib launcher's
    ``n_jobs`` (``hydra/launcher=parallel``); None outside a multirun or with another launcher."""
    if not HydraConfig.initialized():
        return None
    hydra_cfg = HydraConfig.get()
    if hydra_cfg.mode != RunMode.MULTIRUN or "joblib" not in str(hydra_cfg.launcher.get("_target_", "")):
        return None
    jobs = int(hydra_cfg.launcher.get("n_jobs", 1))
    return jobs if jobs > 0 else os.cpu_count() or 1


def configure_threads(threads: int | None, jobs: int | None = None, cores: int | None = None) -> int:
    """Set torch's intra-op threads and return them: ``threads`` when given; otherwise, with ``jobs``
    processes sharing the machine, an equal share of its ``cores`` (at least 1): torch in each would
    otherwise start a thread per core, and processes whose threads outnumber the cores stall each other
    several times over; otherwise torch's default.

    Raises:
        ConfigError: for ``threads`` below 1.
    """
    if threads is not None:
        if int(threads) < 1:
            raise ConfigError(f"threads={threads}: expected a positive number of torch threads, or null")
        torch.set_num_threads(int(threads))
    elif jobs is not None and jobs > 1:
        cores = cores or len(os.sched_getaffinity(0))
        torch.set_num_threads(max(1, cores // jobs))
    return torch.get_num_threads()


def train(cfg: DictConfig, output_dir: Path | str | None = None) -> dict:
    """Run the configured task's folds, write ``results.json``; returns the results (``{}`` when the model
    has nothing to train on the data, or on the non-zero ranks of a distributed run). Torch's threads
    are set first (:func:`configure_threads` from ``cfg.threads``), and freed memory is kept for reuse
    (`mmnet.tasks.allocator.reuse_freed_memory`); up to :func:`fold_workers` folds train at once, each in
    a process of one thread, and with ``parallel_folds`` null a fold starts beside others only while no
    other job's tasks are runnable (`mmnet.tasks.parallel.OtherTasks`).

    Raises:
        ConfigError: for an unknown ``task.name``, a key no schema declares (`mmnet.config.unknown_keys`),
            early stopping without validation, or a GPU asked for where CUDA has none.
    """
    if cfg.task.name not in JOBS:
        raise ConfigError(f"task.name={cfg.task.name!r}: expected one of {sorted(JOBS)}")
    if unknown := unknown_keys(cfg):
        raise ConfigError(
            f"{', '.join(unknown)}: no such key, so nothing would read it (a +key=value override adds a "
            "key; to set one the config has, leave out the +; python train.py --cfg job lists them)"
        )
    no_validation = OmegaConf.select(cfg, "cv.validation") == "none"
    if no_validation and OmegaConf.select(cfg, "callbacks.early_stopping.enabled"):
        raise ConfigError(EARLY_STOPPING_NEEDS_VALIDATION)  # before any data is read (the fold's too)
    if cfg.trainer.accelerator in ("gpu", "cuda") and not torch.cuda.is_available():
        raise ConfigError(
            f"trainer.accelerator={cfg.trainer.accelerator}: this machine has no CUDA device; leave out "
            "trainer=gpu (the default trainer's accelerator auto uses the CPU here)"
        )
    configure_threads(cfg.get("threads"), parallel_jobs())
    reuse_freed_memory()
    workers = fold_workers(cfg, parallel_jobs() or 1)
    run_dir = Path(output_dir) if output_dir is not None else Path(cfg.output_dir)
    adapt = cfg.get("parallel_folds") is None  # the default adapts to a busy machine; a setting is kept
    return cross_validate(JOBS[cfg.task.name](cfg), run_dir, workers=workers, adapt_to_load=adapt)


def fold_workers(cfg: DictConfig, sweep_jobs: int = 1, cores: int | None = None) -> int:
    """How many of a run's folds train at once, each in a forked process of one torch thread
    (`mmnet.tasks.folds.cross_validate`).

    ``parallel_folds`` when given. Otherwise, for a run on the CPU in one process with ``threads`` null or
    1: this job's share of the cores (``cores / sweep_jobs``), at most `MAX_FOLD_WORKERS`, from which
    `cross_validate` takes the number that finishes the folds left soonest
    (`mmnet.tasks.parallel.quickest_workers`); else 1 (an accelerator or a distributed run, whose folds
    each use the whole device or every process, or ``threads`` above 1, which asks for one fold at a time
    on that many threads). On the project's 2-core CPU two one-thread folds at once train 1.5x as fast as
    one fold on two threads.

    Raises:
        ConfigError: for ``parallel_folds`` below 1, or above 1 with ``threads`` above 1 (a forked fold
            can use one thread only, `mmnet.tasks.parallel.run_forked`).
    """
    chosen, threads = cfg.get("parallel_folds"), cfg.get("threads")
    if chosen is not None:
        if int(chosen) < 1:
            raise ConfigError(
                f"parallel_folds={chosen}: expected a positive number of folds at once, or null"
            )
        if int(chosen) > 1 and threads is not None and int(threads) > 1:
            raise ConfigError(
                f"parallel_folds={chosen} with threads={threads}: folds trained at once run one torch thread "
                "each; set threads=1 (or null), or parallel_folds=1 to train one fold at a time on more"
            )
        return int(chosen)
    t = cfg.trainer
    on_cpu = t.accelerator == "cpu" or (t.accelerator == "auto" and not torch.cuda.is_available())
    one_process = str(t.devices) in ("1", "auto") and t.strategy in ("auto", None)
    if not on_cpu or not one_process or (threads is not None and int(threads) > 1):
        return 1
    cores = cores or len(os.sched_getaffinity(0))
    return max(1, min(MAX_FOLD_WORKERS, cores // sweep_jobs))


def objective(results: dict) -> float | None:
    """What a hyper-parameter search maximises: the mean over folds of the selected models' accuracy on
    the validation objects (``results["val_accuracy"]``), never a test score; None when the run has no
    validation (``cv.validation=none``) or is not a categorization run."""
    value = results.get("val_accuracy") if results else None
    return float(value["mean"]) if value else None
