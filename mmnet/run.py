"""The jobs behind the entry points: ``train(cfg)`` runs the cross-validation and writes a run's outputs.

For each fold (all of ``cv.k`` by default, ``cv.folds=[0]`` for one): train a `ClassificationTask` with
Lightning, select the checkpoint on the fold's validation objects, test it on the held-out objects, and
save per-example predictions (``fold<k>/predictions.pt``) and metrics (``fold<k>/metrics.json``). Then
``results.json`` holds per-fold and mean +- std accuracy and macro F1. A fold whose metrics exist is
skipped when the same command is run again on the same output folder, and a fold interrupted mid-training
resumes from its ``last.ckpt``.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import lightning
import numpy as np
import torch
from lightning.pytorch.callbacks import EarlyStopping, ModelCheckpoint, RichProgressBar
from lightning.pytorch.loggers import TensorBoardLogger
from omegaconf import DictConfig, OmegaConf
from rich.console import Console
from rich.table import Table
from torchmetrics.functional.classification import (
    multiclass_accuracy,
    multiclass_confusion_matrix,
    multiclass_f1_score,
)

from mmnet.data.datamodules import ExplorationDataModule
from mmnet.data.prepare import PreparedData, prepare_data, summary
from mmnet.report.plots import confusion_figure
from mmnet.tasks.classify import ClassificationTask

log = logging.getLogger(__name__)


def _print_summary(info: dict) -> None:
    console = Console()
    table = Table(
        title=f"{info['behavior']} ({info['folder']}): {info['recordings']} recordings, "
        f"{info['objects']} objects, {info['categories']} categories"
    )
    table.add_column("modality")
    table.add_column("per-example shape")
    table.add_column("rate (Hz)")
    for m, shape in info["shapes"].items():
        table.add_row(m, " x ".join(map(str, shape)), f"{info['rates_hz'][m]:g}")
    console.print(table)
    for fold in info["folds"]:
        console.print(
            f"fold {fold['fold']}: train {fold['train']}, val {fold['val']}, test {fold['test']} "
            f"(tests {', '.join(fold['test_objects'][:3])}, ...)"
        )
    if info["skipped"]:
        console.print(f"[yellow]{len(info['skipped'])} recording(s) skipped:[/yellow]")
        for p in info["skipped"]:
            console.print(f"  {p['recording']}: {p['path']} ({p['kind']}; expected {p['expected']})")


def write_json(path: Path, obj) -> None:
    """Write atomically: a killed run leaves the old file or the new one."""
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=2))
    tmp.replace(path)


def save_torch(path: Path, obj) -> None:
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    torch.save(obj, tmp)
    tmp.replace(path)


def make_trainer(cfg: DictConfig, fold_dir: Path, monitor: str = "val_acc") -> lightning.Trainer:
    """The fold's Lightning trainer: best (by ``monitor``, maximised) and last checkpoints, TensorBoard."""
    t = cfg.trainer
    callbacks = [
        ModelCheckpoint(
            dirpath=fold_dir / "checkpoints",
            filename="best",
            monitor=monitor,
            mode="max",
            save_last=True,
            auto_insert_metric_name=False,
        )
    ]
    if cfg.callbacks.early_stopping.enabled:
        callbacks.append(
            EarlyStopping(monitor=monitor, mode="max", patience=cfg.callbacks.early_stopping.patience)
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
        logger=TensorBoardLogger(str(fold_dir), name="tb", version=""),
        enable_progress_bar=cfg.progress,
        enable_model_summary=False,
        default_root_dir=str(fold_dir),
    )


def finished_metrics(fold_dir: Path, what: str) -> dict | None:
    """The metrics of a fold (or split) that finished in an earlier run of the same command, else None."""
    path = fold_dir / "metrics.json"
    if not path.is_file():
        return None
    log.info("%s finished before: reusing %s", what, path)
    return json.loads(path.read_text())


def model_options(cfg: DictConfig) -> dict:
    """``cfg.model`` as a plain dict without its ``name`` (what a task's model builder takes)."""
    return {k: v for k, v in OmegaConf.to_container(cfg.model, resolve=True).items() if k != "name"}


def fit_and_select(
    cfg: DictConfig, task: lightning.LightningModule, datamodule, fold_dir: Path, monitor: str = "val_acc"
) -> tuple[lightning.Trainer, lightning.LightningModule | None]:
    """Fit ``task`` (resuming from the fold's ``last.ckpt``); returns the trainer and the task at its best
    checkpoint by ``monitor`` (None on the non-zero ranks of a distributed run)."""
    trainer = make_trainer(cfg, fold_dir, monitor)
    last = fold_dir / "checkpoints" / "last.ckpt"
    trainer.fit(task, datamodule, ckpt_path=str(last) if last.is_file() else None)
    if not trainer.is_global_zero:
        return trainer, None
    best = fold_dir / "checkpoints" / "best.ckpt"
    return trainer, type(task).load_from_checkpoint(best, map_location="cpu") if best.is_file() else task


def _predict(task: ClassificationTask, datamodule: ExplorationDataModule, fractions: list[float]) -> dict:
    """Per test example: object, execution, label, probabilities, and probabilities over interaction time."""
    task.eval()
    objects, executions, ids, labels, over_time = [], [], [], [], []
    rows = datamodule.fold.test
    features = datamodule.features
    for batch in datamodule.test_dataloader():
        batch = {k: v.to(task.device) if torch.is_tensor(v) else v for k, v in batch.items()}
        over_time.append(task.probabilities(batch, fractions).cpu())
        labels.append(batch["label"].cpu())
        objects += list(batch["object"])
        executions += batch["execution"].tolist()
    ids = [features.recording_ids[i] for i in rows]
    probs_over_time = torch.cat(over_time)
    duration_s = features.arrays["vision"].shape[1] / features.rates_hz["vision"]
    return {
        "classes": features.classes,
        "objects": objects,
        "executions": executions,
        "recording_ids": ids,
        "labels": torch.cat(labels),
        "probs": probs_over_time[:, -1],
        "probs_over_time": probs_over_time,
        "time_s": torch.tensor(fractions) * duration_s,
    }


def fold_metrics(predictions: dict) -> dict:
    probs, labels = predictions["probs"], predictions["labels"]
    n = len(predictions["classes"])
    return {
        "accuracy": float(multiclass_accuracy(probs, labels, n, average="micro")),
        "macro_f1": float(multiclass_f1_score(probs, labels, n, average="macro")),
        "per_class_f1": multiclass_f1_score(probs, labels, n, average="none").tolist(),
        "confusion": multiclass_confusion_matrix(probs, labels, n).tolist(),
    }


def run_fold(
    cfg: DictConfig, data: PreparedData, fold_index: int, run_dir: Path, modalities: list[str]
) -> dict:
    """Train, select and test one fold on ``modalities``; reuse its metrics when it finished before."""
    fold = next(f for f in data.folds if f.index == fold_index)
    fold_dir = run_dir / f"fold{fold.index}"
    if (done := finished_metrics(fold_dir, f"fold {fold.index}")) is not None:
        return done
    fold_dir.mkdir(parents=True, exist_ok=True)
    lightning.seed_everything(cfg.seed + fold.index, workers=True, verbose=False)
    datamodule = ExplorationDataModule(
        data.features,
        fold,
        batch_size=cfg.data.batch_size,
        num_workers=cfg.data.num_workers,
        pin_memory=cfg.data.pin_memory,
        seed=cfg.seed + fold.index,
        modalities=modalities,
    )
    model_cfg = model_options(cfg) | {"modalities": modalities}
    task = ClassificationTask(
        datamodule.spec,
        model_cfg,
        lr=cfg.optim.lr,
        weight_decay=cfg.optim.weight_decay,
        label_smoothing=cfg.optim.label_smoothing,
    )
    trainer, task = fit_and_select(cfg, task, datamodule, fold_dir)
    if task is None:
        return {}
    fractions = [float(f) for f in np.linspace(0.1, 1.0, cfg.eval.time_steps)]
    predictions = _predict(task, datamodule, fractions)
    save_torch(fold_dir / "predictions.pt", predictions)
    metrics = {
        "fold": fold.index,
        "test_objects": list(fold.test_groups),
        "val_objects": list(fold.val_groups),
        **fold_metrics(predictions),
    }
    _log_test_metrics(trainer, metrics, predictions["classes"])
    write_json(fold_dir / "metrics.json", metrics)
    log.info(
        "fold %d: test accuracy %.3f, macro F1 %.3f", fold.index, metrics["accuracy"], metrics["macro_f1"]
    )
    return metrics


def _log_test_metrics(trainer: lightning.Trainer, metrics: dict, classes: list[str]) -> None:
    """Per-class F1 and confusion matrix of the selected checkpoint's test, into the fold's TensorBoard."""
    writer = trainer.logger.experiment
    step = trainer.global_step
    writer.add_scalar("test/accuracy", metrics["accuracy"], step)
    writer.add_scalar("test/macro_f1", metrics["macro_f1"], step)
    for name, value in zip(classes, metrics["per_class_f1"], strict=True):
        writer.add_scalar(f"test_f1/{name}", value, step)
    writer.add_figure("test/confusion", confusion_figure(np.array(metrics["confusion"]), classes), step)
    writer.flush()


def aggregate(per_fold: list[dict], classes: list[str]) -> dict:
    out = {"classes": classes, "folds": per_fold}
    for key in ("accuracy", "macro_f1"):
        values = np.array([f[key] for f in per_fold])
        out[key] = {
            "mean": float(values.mean()),
            "std": float(values.std(ddof=0)),
            "per_fold": values.tolist(),
        }
    return out


def train(cfg: DictConfig, output_dir: Path | str | None = None) -> dict:
    """Run the configured task's cross-validation, write ``results.json``; returns the results.

    ``task=categorize`` runs below; ``task=segment`` runs `mmnet.run_segment.train_segmentation`,
    ``task=contents`` `mmnet.run_contents.train_contents`.
    """
    run_dir = Path(output_dir) if output_dir is not None else Path(cfg.output_dir)
    if cfg.task.name == "segment":
        from mmnet.run_segment import train_segmentation

        return train_segmentation(cfg, run_dir)
    if cfg.task.name == "contents":
        from mmnet.run_contents import train_contents

        return train_contents(cfg, run_dir)
    if cfg.task.name != "categorize":
        raise ValueError(f"task.name={cfg.task.name!r}: expected 'categorize', 'segment' or 'contents'")
    data = prepare_data(cfg)
    info = summary(data)
    _print_summary(info)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json(run_dir / "data_summary.json", info)
    write_json(run_dir / "skipped.json", info["skipped"])
    modalities = [m for m in cfg.model.modalities if m in data.features.arrays]
    if not modalities:  # e.g. the audio model on look: a sweep over all pairs goes on past it
        Console().print(
            f"[yellow]{data.behavior.name} records none of {list(cfg.model.modalities)}: "
            f"nothing to train for model {cfg.model.name}[/yellow]"
        )
        write_json(run_dir / "not_applicable.json", {"behavior": data.behavior.name, "model": cfg.model.name})
        return {}
    if len(modalities) < len(cfg.model.modalities):
        log.warning("%s records only %s: model %s uses those", data.behavior.name, modalities, cfg.model.name)
    per_fold = [run_fold(cfg, data, fold.index, run_dir, modalities) for fold in data.folds]
    if not all(per_fold):  # non-zero ranks of a distributed run
        return {}
    results = aggregate(per_fold, data.features.classes) | {
        "behavior": data.behavior.name,
        "model": cfg.model.name,
        "data": cfg.data.name,
    }
    write_json(run_dir / "results.json", results)
    Console().print(
        f"[bold]{cfg.model.name} on {data.behavior.name}: accuracy "
        f"{100 * results['accuracy']['mean']:.1f} +- {100 * results['accuracy']['std']:.1f}%, "
        f"macro F1 {results['macro_f1']['mean']:.3f} over {len(per_fold)} fold(s) -> {run_dir}"
    )
    return results
