"""The Lightning fit of one fold, the same for every family that trains with Lightning.

`fit_and_select` fits a task (resuming from the fold's ``last.ckpt``) and returns it at its best
validation checkpoint. The trainer (`make_trainer`) writes ``best.ckpt`` by the task's ``monitor`` and
``last.ckpt`` every epoch, atomically (`AtomicCheckpointIO`), with the random states (`RandomStates`) and
the training order's generator (`mmnet.data.datamodule.FoldDataModule.state_dict`) in both, so that a
killed fit resumes to exactly what an uninterrupted one computes.
"""

from __future__ import annotations

import logging
import random
import warnings
from pathlib import Path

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
from omegaconf import DictConfig

from mmnet.errors import ConfigError
from mmnet.files import save_torch
from mmnet.tasks.base import BaseTask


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


EARLY_STOPPING_NEEDS_VALIDATION = (
    "callbacks.early_stopping needs validation; cv.validation=none trains a fixed number of epochs"
)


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


def make_trainer(cfg: DictConfig, fold_dir: Path, monitor: str | None, mode: str) -> lightning.Trainer:
    """The fold's Lightning trainer: ``best.ckpt`` (by ``monitor``), ``last.ckpt`` (every epoch, whatever
    the validation did: what a killed fit resumes from), the random states in both, TensorBoard logs.

    ``monitor`` None: no validation at all (``cv.validation=none``): ``best.ckpt`` is the last epoch's.

    Raises:
        ConfigError: early stopping without validation.
    """
    quiet_lightning()
    t = cfg.trainer
    checkpoints = fold_dir / "checkpoints"
    if monitor is None and cfg.callbacks.early_stopping.enabled:
        raise ConfigError(EARLY_STOPPING_NEEDS_VALIDATION)
    callbacks = [
        RandomStates(),
        LearningRateMonitor(logging_interval="epoch"),
        # no version counter: a run killed after its first best.ckpt and before its first last.ckpt
        # restarts from scratch, and its best must replace that file, not go to best-v1.ckpt beside it
        ModelCheckpoint(
            dirpath=checkpoints, filename="best", monitor=monitor, mode=mode, enable_version_counter=False
        ),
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
        # None is Lightning's 1.0 without its note, printed for every fold, that all batches are used
        limit_train_batches=None if t.limit_train_batches == 1.0 else t.limit_train_batches,
        limit_val_batches=None if monitor is not None else 0,
        num_sanity_val_steps=None if monitor is not None else 0,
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
    checkpoint by ``task.monitor`` (None on the non-zero ranks of a distributed run). With
    ``cv.validation=none`` nothing is validated and the last epoch's model is kept."""
    validate = cfg.cv.get("validation", "objects") != "none"
    trainer = make_trainer(cfg, fold_dir, task.monitor if validate else None, task.mode)
    last = fold_dir / "checkpoints" / "last.ckpt"
    trainer.fit(task, datamodule, ckpt_path=str(last) if last.is_file() else None)
    if not trainer.is_global_zero:
        return trainer, None
    best = fold_dir / "checkpoints" / "best.ckpt"
    return trainer, type(task).load_from_checkpoint(best, map_location="cpu") if best.is_file() else task
