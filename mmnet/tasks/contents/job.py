"""The contents job (``task=contents``): the bottle paper's protocol for one action (or all) and target.

For each split (``cv.repeats`` of them; the paper has one), in ``fold<k>/``: 5:1 train/test per class by
whole trials, then 4:1 of the training trials for validation; train on the examples of the training
clips, keep the checkpoint with the best validation accuracy, and on the test examples save
``predictions.pt`` (per example: label, probabilities, bottle) and ``metrics.json`` (accuracy, accuracy
per class, per content and per (content, fill)). ``results.json`` holds mean +- std over splits.
"""

from __future__ import annotations

import logging
from collections import defaultdict
from pathlib import Path

import lightning
import numpy as np
import torch
from omegaconf import DictConfig

from mmnet.data.bottles.datamodule import BottleDataModule, target_classes, target_label
from mmnet.data.bottles.prepare import PreparedBottles, prepare_bottles
from mmnet.data.splits import split_per_class
from mmnet.errors import ConfigError
from mmnet.files import save_torch, write_json
from mmnet.tasks.contents.task import ContentsTask
from mmnet.tasks.folds import model_options, summarize
from mmnet.tasks.trainer import fit_and_select

log = logging.getLogger(__name__)

FEATURES = {"bigru": "mfcc", "vggish": "log_mel"}
"""model.kind -> the feature stream it reads: MFCC frames or VGGish log-mel patches."""


def split_rows(data: PreparedBottles, target: str, seed: int) -> dict[str, np.ndarray]:
    """Train / validation / test clip rows: 5:1 per class by trial, then 4:1 of the training trials."""
    labels = [target_label(target, b) for b in data.table.bottles]
    trials = data.table.trials
    train_all, test = split_per_class(labels, trials, (5, 1), seed)
    train, val = split_per_class(
        [labels[i] for i in train_all], [trials[i] for i in train_all], (4, 1), seed + 1
    )
    return {"train": train_all[train], "val": train_all[val], "test": test}


MIN_TRIALS = 3
"""Trials a bottle needs: 5:1 per class by trial leaves one to test, 4:1 of the rest one to validate."""


def _check_enough_trials(data: PreparedBottles) -> None:
    """Raises a ValueError naming the bottle with the fewest trials when it has fewer than `MIN_TRIALS`."""
    trials: dict = defaultdict(set)
    for bottle, trial in zip(data.table.bottles, data.table.trials, strict=True):
        trials[bottle].add(trial)
    bottle, seen = min(trials.items(), key=lambda item: len(item[1]))
    if len(seen) < MIN_TRIALS:
        raise ConfigError(
            f"task=contents splits each class 5:1 by trial, then the training trials 4:1: every bottle needs "
            f"at least {MIN_TRIALS} trials, and {bottle} has {len(seen)}; record or generate more "
            f"(python -m mmnet.data.synth bottles --trials {MIN_TRIALS} or more, data.generate.trials)"
        )


@torch.no_grad()
def _predict(task: ContentsTask, datamodule: BottleDataModule) -> dict:
    task.eval()
    labels, probs, bottles = [], [], []
    for batch in datamodule.test_dataloader():
        probs.append(task(batch).softmax(-1))
        labels.append(batch["label"])
        bottles += [(str(c), str(f)) for c, f in batch["bottle"]]
    return {
        "classes": task.classes,
        "labels": torch.cat(labels),
        "probs": torch.cat(probs),
        "bottles": bottles,
    }


def split_metrics(predictions: dict) -> dict:
    """Accuracy overall, per class, per content and per (content, fill) bottle."""
    right = (predictions["probs"].argmax(-1) == predictions["labels"]).numpy()
    groups: dict[str, dict[str, list[bool]]] = {
        "per_class": defaultdict(list),
        "per_content": defaultdict(list),
        "per_bottle": defaultdict(list),
    }
    for ok, label, (content, fill) in zip(
        right, predictions["labels"].tolist(), predictions["bottles"], strict=True
    ):
        groups["per_class"][predictions["classes"][label]].append(ok)
        groups["per_content"][content].append(ok)
        groups["per_bottle"][f"{content} {fill}"].append(ok)
    out = {"accuracy": float(right.mean()), "examples": int(len(right))}
    for name, values in groups.items():
        out[name] = {k: float(np.mean(v)) for k, v in sorted(values.items())}
    return out


class ContentsJob:
    """The splits of one action and target for one model (`mmnet.tasks.folds.FamilyJob`)."""

    name = "contents"

    def __init__(self, cfg: DictConfig) -> None:
        if cfg.action is None:
            raise ConfigError("task=contents needs an action: action=yaw|roll|pitch|shake|all")
        if cfg.cv.kind != "per_class":
            raise ConfigError(
                f"task=contents splits 5:1 per class (cv=per_class), got cv.kind={cfg.cv.kind!r}"
            )
        if cfg.model.kind not in FEATURES:
            raise ConfigError(f"model.kind={cfg.model.kind!r}: expected one of {sorted(FEATURES)}")
        self.cfg = cfg
        self.data: PreparedBottles | None = None

    def prepare(self, run_dir: Path) -> list[int]:
        cfg = self.cfg
        self.data = prepare_bottles(cfg)
        write_json(run_dir / "skipped.json", [p.as_dict() for p in self.data.skipped])
        _check_enough_trials(self.data)
        return list(range(cfg.cv.repeats)) if cfg.cv.folds is None else list(cfg.cv.folds)

    def run_fold(self, index: int, fold_dir: Path) -> dict | None:
        cfg = self.cfg
        seed = cfg.cv.seed + index
        lightning.seed_everything(seed, workers=True, verbose=False)
        rows = split_rows(self.data, cfg.target, seed)
        datamodule = BottleDataModule(
            self.data,
            rows,
            cfg.action.name,
            cfg.target,
            FEATURES[cfg.model.kind],
            batch_size=cfg.data.batch_size,
            num_workers=cfg.data.num_workers,
            pin_memory=cfg.data.pin_memory,
            seed=seed,
        )
        task = ContentsTask(datamodule.spec, model_options(cfg), cfg.optim.lr, cfg.optim.weight_decay)
        _, task = fit_and_select(cfg, task, datamodule, fold_dir)
        if task is None:
            return None
        predictions = _predict(task.cpu(), datamodule)
        save_torch(fold_dir / "predictions.pt", predictions)
        metrics = {"fold": index, "train_clips": len(rows["train"]), "test_clips": len(rows["test"])}
        metrics |= split_metrics(predictions)
        log.info(
            "fold %d: test accuracy %.3f over %d examples", index, metrics["accuracy"], metrics["examples"]
        )
        return metrics

    def results(self, per_fold: list[dict]) -> dict:
        cfg = self.cfg
        results = {
            "model": cfg.model.name,
            "action": cfg.action.name,
            "target": cfg.target,
            "data": cfg.data.name,
            "classes": [str(c) for c in target_classes(cfg.target)],
            "folds": per_fold,
            **summarize(per_fold, ("accuracy",)),
        }
        for key in ("per_content", "per_bottle", "per_class"):
            names = per_fold[0][key]
            results[key] = {n: float(np.mean([s[key].get(n, np.nan) for s in per_fold])) for n in names}
        return results

    def describe(self, results: dict) -> str:
        accuracy = results["accuracy"]
        return (
            f"{self.cfg.model.name} on {self.cfg.action.name} ({self.cfg.target}): accuracy "
            f"{100 * accuracy['mean']:.1f} +- {100 * accuracy['std']:.1f}%"
        )
