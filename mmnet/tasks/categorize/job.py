"""The categorization job (``task=categorize``): object-based cross-validation on one behavior.

Each fold trains a `CategorizeTask` with Lightning, selects the checkpoint on the fold's validation
objects, tests it on the held-out objects, and saves per-example predictions (``fold<k>/predictions.pt``:
probabilities, also with the inputs truncated to 10%, 20%, ... of the interaction; the validation
objects' in ``fold<k>/val_predictions.pt``) and metrics (``fold<k>/metrics.json``, the validation
accuracy and macro F1 under ``val``). ``results.json`` holds per-fold and mean +- std accuracy and macro
F1, and the validation accuracy (``val_accuracy``: what a hyper-parameter search maximises).

A model of ``kind: svm`` (``model=svm``, the SVM baseline of the paper's Table I) is fitted instead by
`mmnet.tasks.categorize.svm` on hand-crafted features, with no Lightning: the same folds, the same files
(no checkpoints; its per-modality settings, weights and accuracies in ``metrics.json``).
"""

from __future__ import annotations

import logging
from pathlib import Path

import lightning
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from rich.console import Console
from rich.table import Table
from torchmetrics.functional.classification import (
    multiclass_accuracy,
    multiclass_confusion_matrix,
    multiclass_f1_score,
)

from mmnet.data.cy101.datamodule import ExplorationDataModule
from mmnet.data.cy101.handcrafted import HandcraftedCache, VisionParts
from mmnet.data.cy101.prepare import PreparedData, fold_features, load_features, summary
from mmnet.files import save_torch, write_json
from mmnet.report.plots import confusion_figure
from mmnet.tasks.categorize import svm
from mmnet.tasks.categorize.schedules import fusion_model, modality_model, take_modality_networks
from mmnet.tasks.categorize.task import CategorizeTask
from mmnet.tasks.folds import model_options, summarize
from mmnet.tasks.trainer import fit_and_select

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
    for category, n in info["short_categories"].items():
        console.print(f"[yellow]{category} has {n} objects left: it is tested in {n} fold(s) only[/yellow]")
    if info["skipped"]:
        console.print(f"[yellow]{len(info['skipped'])} recording(s) skipped:[/yellow]")
        for p in info["skipped"]:
            console.print(f"  {p['recording']}: {p['path']} ({p['kind']}; expected {p['expected']})")


def _predict(
    task: CategorizeTask, datamodule: ExplorationDataModule, fractions: list[float], split: str = "test"
) -> dict:
    """Per example of ``split``: object, execution, label, probabilities, and probabilities over
    interaction time (at ``fractions`` of it)."""
    task.eval()
    objects, executions, ids, labels, over_time = [], [], [], [], []
    rows = getattr(datamodule.fold, split)
    features = datamodule.features
    for batch in datamodule.loader(split, shuffle=False):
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


def _log_test_metrics(writer, step: int, metrics: dict, classes: list[str]) -> None:
    """Per-class F1 and confusion matrix of the selected checkpoint's test, into the fold's TensorBoard
    (the fold loop logs the scalar metrics of every family)."""
    for name, value in zip(classes, metrics["per_class_f1"], strict=True):
        writer.add_scalar(f"test_f1/{name}", value, step)
    writer.add_figure("test/confusion", confusion_figure(np.array(metrics["confusion"]), classes), step)
    writer.flush()


class CategorizeJob:
    """The folds of one behavior's recordings for one model (`mmnet.tasks.folds.FamilyJob`)."""

    name = "categorize"

    def __init__(self, cfg: DictConfig) -> None:
        self.cfg = cfg
        self.data: PreparedData | None = None
        self.modalities: list[str] = []
        self.is_svm = OmegaConf.select(cfg, "model.kind", default=None) == "svm"
        self.vision_parts: VisionParts | None = None

    def prepare(self, run_dir: Path) -> list[int]:
        cfg = self.cfg
        b, index, features = load_features(cfg)
        write_json(run_dir / "skipped.json", features.meta.get("skipped", []))  # before folding can fail
        self.data = data = PreparedData(b, index, features, fold_features(cfg, features))
        info = summary(data, cfg.cv.k if cfg.cv.kind == "object" else None)
        _print_summary(info)
        write_json(run_dir / "data_summary.json", info)
        self.modalities = [m for m in cfg.model.modalities if m in data.features.arrays]
        if not self.modalities:  # e.g. the audio model on look: a sweep over all pairs goes on past it
            Console().print(
                f"[yellow]{data.behavior.name} records none of {list(cfg.model.modalities)}: "
                f"nothing to train for model {cfg.model.name}[/yellow]"
            )
            write_json(
                run_dir / "not_applicable.json", {"behavior": data.behavior.name, "model": cfg.model.name}
            )
            return []
        if len(self.modalities) < len(cfg.model.modalities):
            log.warning(
                "%s records only %s: model %s uses those", data.behavior.name, self.modalities, cfg.model.name
            )
        if self.is_svm and "vision" in self.modalities:
            cache = HandcraftedCache(workers=cfg.workers or None, progress=cfg.progress)
            self.vision_parts = cache.load(data.features, svm.settings_of(cfg))
        return [fold.index for fold in data.folds]

    def run_fold(self, index: int, fold_dir: Path) -> dict | None:
        """Train, select and test one fold on the modalities the behavior records."""
        cfg, data = self.cfg, self.data
        fold = next(f for f in data.folds if f.index == index)
        if self.is_svm:
            return self._run_svm_fold(fold, fold_dir)
        lightning.seed_everything(cfg.seed + fold.index, workers=True, verbose=False)
        datamodule = self._datamodule(fold, self.modalities)
        options = model_options(cfg) | {"modalities": self.modalities}
        trainer, task = self._fit(options.pop("schedule", "joint"), fold, fold_dir, datamodule, options)
        if task is None:
            return None
        fractions = [float(f) for f in np.linspace(0.1, 1.0, cfg.eval.time_steps)]
        predictions = _predict(task, datamodule, fractions)
        save_torch(fold_dir / "predictions.pt", predictions)
        metrics = {
            "fold": fold.index,
            "test_objects": list(fold.test_groups),
            "val_objects": list(fold.val_groups),
            "train_objects": list(fold.train_groups),
            **fold_metrics(predictions),
        }
        if len(fold.val):  # the selected model on the validation objects (none with cv.validation=none)
            val_predictions = _predict(task, datamodule, [1.0], split="val")
            save_torch(fold_dir / "val_predictions.pt", val_predictions)
            scores = fold_metrics(val_predictions)
            metrics["val"] = {"accuracy": scores["accuracy"], "macro_f1": scores["macro_f1"]}
            metrics["val_accuracy"] = scores["accuracy"]
        if trainer is not None:
            _log_test_metrics(trainer.logger.experiment, trainer.global_step, metrics, predictions["classes"])
        else:  # the late schedule trains nothing of its own
            from torch.utils.tensorboard import SummaryWriter

            with SummaryWriter(str(fold_dir / "tb")) as writer:
                _log_test_metrics(writer, 0, metrics, predictions["classes"])
        log.info(
            "fold %d: test accuracy %.3f, macro F1 %.3f", fold.index, metrics["accuracy"], metrics["macro_f1"]
        )
        return metrics

    def _datamodule(self, fold, modalities: list[str]) -> ExplorationDataModule:
        cfg = self.cfg
        return ExplorationDataModule(
            self.data.features,
            fold,
            batch_size=cfg.data.batch_size,
            num_workers=cfg.data.num_workers,
            pin_memory=cfg.data.pin_memory,
            seed=cfg.seed + fold.index,
            modalities=modalities,
        )

    def _task(self, spec, options: dict, frozen: bool = False) -> CategorizeTask:
        cfg = self.cfg
        return CategorizeTask(
            spec,
            options,
            lr=cfg.optim.lr,
            weight_decay=cfg.optim.weight_decay,
            label_smoothing=cfg.optim.label_smoothing,
            frozen=frozen,
        )

    def _fit(self, schedule: str, fold, fold_dir: Path, datamodule, options: dict):
        """The fold's trainer (None when nothing was fitted) and selected task, trained by ``schedule``
        (`mmnet.tasks.categorize.schedules`): the modality networks of ``staged`` and ``late`` train
        first, each in ``fold<k>/modality_<name>/``. The task is None on non-zero ranks."""
        cfg = self.cfg
        multimodal = fusion_model(options, schedule)
        if schedule == "joint":
            return fit_and_select(cfg, self._task(datamodule.spec, multimodal), datamodule, fold_dir)
        networks = {}
        for m in self.modalities:
            alone = self._datamodule(fold, [m])
            task = self._task(alone.spec, modality_model(options, m))
            _, networks[m] = fit_and_select(cfg, task, alone, fold_dir / f"modality_{m}")
            if networks[m] is None:
                return None, None
        task = self._task(datamodule.spec, multimodal, frozen=schedule == "staged")
        take_modality_networks(task, networks)
        if schedule == "late":
            return None, task
        return fit_and_select(cfg, task, datamodule, fold_dir)

    def _run_svm_fold(self, fold, fold_dir: Path) -> dict:
        """Fit, select and test the SVM baseline on one fold (`mmnet.tasks.categorize.svm`)."""
        from torch.utils.tensorboard import SummaryWriter

        fractions = [float(f) for f in np.linspace(0.1, 1.0, self.cfg.eval.time_steps)]
        result = svm.fit_and_predict(
            self.cfg, self.data.features, self.vision_parts, fold, self.modalities, fractions
        )
        save_torch(fold_dir / "predictions.pt", result.predictions)
        metrics = {
            "fold": fold.index,
            "test_objects": list(fold.test_groups),
            "val_objects": list(fold.val_groups),
            "train_objects": list(fold.train_groups),
            **fold_metrics(result.predictions),
            **result.metrics,
        }
        with SummaryWriter(str(fold_dir / "tb")) as writer:
            _log_test_metrics(writer, 0, metrics, result.predictions["classes"])
        log.info(
            "fold %d: test accuracy %.3f, macro F1 %.3f (%s)",
            fold.index,
            metrics["accuracy"],
            metrics["macro_f1"],
            ", ".join(f"{m} {metrics[f'accuracy_{m}']:.3f}" for m in self.modalities),
        )
        return metrics

    def results(self, per_fold: list[dict]) -> dict:
        return {
            "classes": self.data.features.classes,
            "folds": per_fold,
            **summarize(
                per_fold,
                ("accuracy", "macro_f1", "val_accuracy", *(f"accuracy_{m}" for m in self.modalities)),
            ),
            "behavior": self.data.behavior.name,
            "model": self.cfg.model.name,
            "data": self.cfg.data.name,
        }

    def describe(self, results: dict) -> str:
        per_modality = [
            f"{m} {100 * results[f'accuracy_{m}']['mean']:.1f}%"
            for m in self.modalities
            if f"accuracy_{m}" in results
        ]
        return (
            f"{self.cfg.model.name} on {self.data.behavior.name}: accuracy "
            f"{100 * results['accuracy']['mean']:.1f} +- {100 * results['accuracy']['std']:.1f}%, "
            f"macro F1 {results['macro_f1']['mean']:.3f}"
            + (f" (alone: {', '.join(per_modality)})" if per_modality else "")
        )
