"""The one fold loop of every task family.

A family supplies a `FamilyJob`: how to prepare its data, which folds there are, the body of one fold
(train, select on validation, test; returns the fold's metrics) and how to summarise them. The loop here
does the rest the same way for all: a fold whose ``fold<k>/metrics.json`` exists is reused when the
same command runs again on the same output folder, a fold interrupted mid-training resumes exactly from
its ``last.ckpt`` (`mmnet.tasks.trainer`), every file is written atomically, each finished fold's
metrics go to its TensorBoard (`log_fold`), and ``results.json`` holds per-fold values with mean ± std
over folds (`summarize`). With ``workers`` above 1 the folds left to run train at once, each in a forked
process of its own with one torch thread (`mmnet.tasks.parallel.run_forked`); a fold computes the same
there as here with one thread.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Protocol

import numpy as np
from omegaconf import DictConfig, OmegaConf
from rich.console import Console

from mmnet.files import write_json
from mmnet.tasks.parallel import OtherTasks, quickest_workers, run_forked

log = logging.getLogger(__name__)


class FamilyJob(Protocol):
    """What a task family supplies to `cross_validate`."""

    name: str
    """The family (``categorize``, ``segment``, ``contents``), written as ``results.json``'s ``task``."""
    cfg: DictConfig
    """The run's composed config."""

    def prepare(self, run_dir: Path) -> list[int]:
        """Prepare the data and write the run's data files; returns the fold indices to run (none: the
        configured model has nothing to train on this data)."""

    def run_fold(self, index: int, fold_dir: Path) -> dict | None:
        """Train, select and test fold ``index`` in ``fold_dir``; its metrics, or None off rank 0."""

    def results(self, per_fold: list[dict]) -> dict:
        """``results.json`` of the folds' metrics (without ``task``)."""

    def describe(self, results: dict) -> str:
        """One line for the console."""


def cross_validate(job: FamilyJob, run_dir: Path, workers: int = 1, adapt_to_load: bool = False) -> dict:
    """Run every fold of ``job`` that has not finished before, then write ``results.json``.

    Args:
        workers: folds trained at once, each in a forked process with one torch thread (at most the
            folds left); 1 runs them here, one after another, with this process's threads (what a
            distributed run must do: every rank takes part in every fold).
        adapt_to_load: with ``workers`` above 1, take ``workers`` as the cores to use: train the number
            of folds at once that finishes the folds left soonest on them
            (`mmnet.tasks.parallel.quickest_workers`), and start a fold beside others only while no other
            job's tasks are runnable (`mmnet.tasks.parallel.OtherTasks`).

    Returns:
        the results, or ``{}`` when there is nothing to train or on the non-zero ranks of a distributed run.
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    indices = job.prepare(run_dir)
    done = {index: finished_metrics(run_dir / f"fold{index}", f"fold {index}") for index in indices}
    left = [index for index in indices if done[index] is None]
    workers = (
        quickest_workers(len(left), workers) if adapt_to_load and workers > 1 else min(workers, len(left))
    )
    if workers > 1:
        log.info("training up to %d folds at once, one torch thread each", workers)
        work = partial(_run_fold_quietly, job, run_dir)
        others = OtherTasks() if adapt_to_load else None
        done |= run_forked(work, left, workers, "folds", job.cfg.progress, other_tasks=others)
    else:
        done |= {index: run_fold(job, run_dir, index) for index in left}
    per_fold = [done[index] for index in indices]
    if not per_fold or any(metrics is None for metrics in per_fold):
        return {}
    results = {"task": job.name, **job.results(per_fold)}
    write_json(run_dir / "results.json", results)
    Console().print(f"[bold]{job.describe(results)} over {len(per_fold)} fold(s) -> {run_dir}")
    return results


def run_fold(job: FamilyJob, run_dir: Path, index: int) -> dict | None:
    """Train, select and test fold ``index`` into ``run_dir/fold<index>``; write its ``metrics.json`` and
    TensorBoard scalars. Returns its metrics (None off rank 0)."""
    fold_dir = run_dir / f"fold{index}"
    fold_dir.mkdir(parents=True, exist_ok=True)
    metrics = job.run_fold(index, fold_dir)
    if metrics is not None:
        write_json(fold_dir / "metrics.json", metrics)
        log_fold(fold_dir, job.cfg, metrics)
    return metrics


def _run_fold_quietly(job: FamilyJob, run_dir: Path, index: int) -> dict | None:
    """`run_fold` in a forked process, without its own progress bars (the parent shows one over the
    folds; bars drawn by several processes at once would overwrite each other)."""
    job.cfg.progress = False  # the child's copy of the config
    return run_fold(job, run_dir, index)


def log_fold(fold_dir: Path, cfg: DictConfig, metrics: dict) -> None:
    """A finished fold's scalar metrics (``test/<name>``, ``val/<name>``) and the run's hyper-parameters
    with them, into the fold's TensorBoard folder, the same way for every family (those that train
    without Lightning too)."""
    from torch.utils.tensorboard import SummaryWriter

    scalars = {f"test/{k}": v for k, v in metrics.items() if _scalar(v)}
    scalars |= {f"val/{k}": v for k, v in (metrics.get("val") or {}).items() if _scalar(v)}
    with SummaryWriter(str(fold_dir / "tb")) as writer:
        for name, value in scalars.items():
            writer.add_scalar(name, value)
        writer.add_hparams(_hyperparameters(cfg), {f"hp/{k}": v for k, v in scalars.items()}, run_name=".")


def _scalar(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and np.isfinite(value)


def _hyperparameters(cfg: DictConfig) -> dict:
    """The settings that tell runs apart (task, data, model, optimiser, epochs, seed) as flat scalars."""
    flat = {
        "task": cfg.task.name,
        "data": cfg.data.name,
        "seed": cfg.seed,
        "max_epochs": cfg.trainer.max_epochs,
    }
    for group in ("model", "optim"):
        for key, value in _flatten(OmegaConf.to_container(cfg[group], resolve=True), group).items():
            flat[key] = value if isinstance(value, int | float | str | bool) else str(value)
    return flat


def _flatten(tree: dict, prefix: str) -> dict:
    """``{"a": {"b": 1}}`` -> ``{"prefix.a.b": 1}``."""
    out = {}
    for key, value in tree.items():
        name = f"{prefix}.{key}"
        out |= _flatten(value, name) if isinstance(value, dict) else {name: value}
    return out


def finished_metrics(fold_dir: Path, what: str) -> dict | None:
    """The metrics of a fold that finished in an earlier run of the same command, else None."""
    path = fold_dir / "metrics.json"
    if not path.is_file():
        return None
    log.info("%s finished before: reusing %s", what, path)
    return json.loads(path.read_text())


def summarize(per_fold: list[dict], keys: Sequence[str]) -> dict:
    """``{key: {"mean", "std", "per_fold"}}`` for each of ``keys`` that every fold has (std over folds,
    ddof 0)."""
    out = {}
    for key in keys:
        if all(key in f for f in per_fold):
            values = np.array([f[key] for f in per_fold], dtype=float)
            out[key] = {"mean": float(values.mean()), "std": float(values.std()), "per_fold": values.tolist()}
    return out


def model_options(cfg: DictConfig) -> dict:
    """``cfg.model`` as a plain dict without its ``name`` (what a task's model builder takes)."""
    return {k: v for k, v in OmegaConf.to_container(cfg.model, resolve=True).items() if k != "name"}
