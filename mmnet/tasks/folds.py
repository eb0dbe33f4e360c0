"""The one fold loop of every task family, and the Lightning fit that each fold's body runs.

A family supplies a `FamilyJob`: how to prepare its data, which folds there are, the body of one fold
(train, select on validation, test; returns the fold's metrics) and how to summarise them. The loop here
does the rest the same way for all: a fold whose ``fold<k>/metrics.json`` exists is reused when the
same command runs again on the same output folder, a fold interrupted mid-training resumes from its
``last.ckpt`` (`fit_and_select`), every file is written atomically, and ``results.json`` holds per-fold
values with mean ± std over folds (`summarize`). A resumed fit continues exactly where the killed one
was: ``last.ckpt`` is written every epoch and holds the random states and the training order's generator,
so a killed and rerun command writes the same ``predictions.pt``, ``metrics.json`` and ``results.json`` as
one that ran through.
"""

from __future__ import annotations

import json
import logging
import random
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import lightning
import numpy as np
import torch
from lightning.pytorch.callbacks import (
    Callback,
    EarlyStopping,
    LearningRateMonitor,
    ModelCheckpoint,
    RichProgressBar,
)
from lightning.pytorch.loggers import TensorBoardLogger
from lightning.pytorch.plugins.io import TorchCheckpointIO
from omegaconf import DictConfig, OmegaConf
from rich.console import Console

from mmnet.files import save_torch, write_json
from mmnet.tasks.base import BaseTask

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


def cross_validate(job: FamilyJob, run_dir: Path) -> dict:
    """Run every fold of ``job`` that has not finished before, then write ``results.json``.

    Returns:
        the results, or ``{}`` when there is nothing to train or on the non-zero ranks of a distributed run.
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    per_fold: list[dict | None] = []
    for index in job.prepare(run_dir):
        fold_dir = run_dir / f"fold{index}"
        metrics = finished_metrics(fold_dir, f"fold {index}")
        if metrics is None:
            fold_dir.mkdir(parents=True, exist_ok=True)
            metrics = job.run_fold(index, fold_dir)
            if metrics is not None:
                write_json(fold_dir / "metrics.json", metrics)
                log_fold(fold_dir, job.cfg, metrics)
        per_fold.append(metrics)  # every rank of a distributed run takes part in every fold
    if not per_fold or any(metrics is None for metrics in per_fold):
        return {}
    results = {"task": job.name, **job.results(per_fold)}
    write_json(run_dir / "results.json", results)
    Console().print(f"[bold]{job.describe(results)} over {len(per_fold)} fold(s) -> {run_dir}")
    return results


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


class RandomStates(Callback):
    """Saves the global random states (Python, numpy, torch, CUDA) in every checkpoint and restores them
    when a fit resumes, so dropout and augmentations draw what the uninterrupted fit would have drawn.
    States are stored as tensors and lists, which checkpoints load with ``weights_only``."""

    def state_dict(self) -> dict:
        version, internal, gauss = random.getstate()
        kind, keys, pos, has_gauss, cached = np.random.get_state()  # noqa: NPY002 (the legacy global RNG)
        state = {
            "python": [version, list(internal), gauss],
            "numpy": [kind, torch.from_numpy(keys.astype(np.int64)), pos, has_gauss, cached],
            "torch": torch.get_rng_state(),
        }
        if torch.cuda.is_available():
            state["cuda"] = torch.cuda.get_rng_state_all()
        return state

    def load_state_dict(self, state_dict: dict) -> None:
        version, internal, gauss = state_dict["python"]
        random.setstate((version, tuple(internal), gauss))
        kind, keys, pos, has_gauss, cached = state_dict["numpy"]
        np.random.set_state((kind, keys.numpy().astype(np.uint32), pos, has_gauss, cached))  # noqa: NPY002
        torch.set_rng_state(state_dict["torch"])
        if "cuda" in state_dict and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(state_dict["cuda"])


class _NoAdvertisement(logging.Filter):
    """Drops Lightning's tip to install its cloud logger, printed for every fold."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "litlogger" not in record.getMessage()


_NO_ADVERTISEMENT = _NoAdvertisement()


def quiet_lightning() -> None:
    """Silence what a user cannot act on: Lightning's cloud-logger tip, and torch's ``LeafSpec``
    deprecation warning that Lightning's own code triggers (idempotent)."""
    logging.getLogger("lightning.pytorch.utilities.rank_zero").addFilter(_NO_ADVERTISEMENT)
    warnings.filterwarnings("ignore", message=r"`isinstance\(treespec, LeafSpec\)` is deprecated")


class AtomicCheckpointIO(TorchCheckpointIO):
    """Checkpoints written to a temporary file and renamed over the old one (`mmnet.files.save_torch`):
    a full disk or a kill mid-write leaves the previous ``last.ckpt`` or ``best.ckpt`` whole."""

    def save_checkpoint(self, checkpoint: dict, path, storage_options=None) -> None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        save_torch(path, checkpoint)


def make_trainer(cfg: DictConfig, fold_dir: Path, monitor: str, mode: str) -> lightning.Trainer:
    """The fold's Lightning trainer: ``best.ckpt`` (by ``monitor``), ``last.ckpt`` (every epoch, whatever
    the validation did: what a killed fit resumes from), the random states in both, TensorBoard logs."""
    quiet_lightning()
    t = cfg.trainer
    checkpoints = fold_dir / "checkpoints"
    callbacks = [
        RandomStates(),
        LearningRateMonitor(logging_interval="epoch"),
        ModelCheckpoint(dirpath=checkpoints, filename="best", monitor=monitor, mode=mode),
        ModelCheckpoint(dirpath=checkpoints, filename="last", enable_version_counter=False),
    ]
    if cfg.callbacks.early_stopping.enabled:
        callbacks.append(
            EarlyStopping(monitor=monitor, mode=mode, patience=cfg.callbacks.early_stopping.patience)
        )
    if cfg.progress:
        callbacks.append(RichProgressBar(leave=False))
    return lightning.Trainer(
        max_epochs=t.max_epochs,
        accelerator=t.accelerator,
        devices=t.devices,
        strategy=t.strategy,
        precision=t.precision,
        deterministic=t.deterministic,
        gradient_clip_val=t.gradient_clip_val,
        log_every_n_steps=t.log_every_n_steps,
        limit_train_batches=t.limit_train_batches,
        callbacks=callbacks,
        logger=TensorBoardLogger(str(fold_dir), name="tb", version="", default_hp_metric=False),
        plugins=[AtomicCheckpointIO()],
        enable_progress_bar=cfg.progress,
        enable_model_summary=False,
        default_root_dir=str(fold_dir),
    )


def fit_and_select(
    cfg: DictConfig, task: BaseTask, datamodule: lightning.LightningDataModule, fold_dir: Path
) -> tuple[lightning.Trainer, BaseTask | None]:
    """Fit ``task`` (resuming from the fold's ``last.ckpt``); returns the trainer and the task at its best
    checkpoint by ``task.monitor`` (None on the non-zero ranks of a distributed run)."""
    trainer = make_trainer(cfg, fold_dir, task.monitor, task.mode)
    last = fold_dir / "checkpoints" / "last.ckpt"
    trainer.fit(task, datamodule, ckpt_path=str(last) if last.is_file() else None)
    if not trainer.is_global_zero:
        return trainer, None
    best = fold_dir / "checkpoints" / "best.ckpt"
    return trainer, type(task).load_from_checkpoint(best, map_location="cpu") if best.is_file() else task
