"""The contents job (``task=contents``): the bottle paper's protocol for one action (or all) and target.

For each split (``cv.repeats`` of them; the paper has one): 5:1 train/test per class by whole trials,
then 4:1 of the training trials for validation; train on the examples of the training clips, keep the
checkpoint with the best validation accuracy, and on the test examples save ``split<k>/predictions.pt``
(per example: label, probabilities, bottle) and ``split<k>/metrics.json`` (accuracy, accuracy per class,
per content and per (content, fill)). ``results.json`` holds mean +- std over splits. A finished split
is reused when the same command runs again on the same output folder.
"""

from __future__ import annotations

import logging
from collections import defaultdict
from pathlib import Path

import lightning
import numpy as np
import torch
from omegaconf import DictConfig
from rich.console import Console

from mmnet.data.bottle_datamodule import BottleDataModule, target_classes, target_label
from mmnet.data.bottle_prepare import PreparedBottles, prepare_bottles
from mmnet.data.bottle_protocol import split_per_class
from mmnet.run import finished_metrics, fit_and_select, model_options, save_torch, write_json
from mmnet.tasks.contents import ContentsTask

log = logging.getLogger(__name__)


def split_rows(data: PreparedBottles, target: str, seed: int) -> dict[str, np.ndarray]:
    """Train / validation / test clip rows: 5:1 per class by trial, then 4:1 of the training trials."""
    labels = [target_label(target, b) for b in data.table.bottles]
    trials = data.table.trials
    train_all, test = split_per_class(labels, trials, (5, 1), seed)
    train, val = split_per_class(
        [labels[i] for i in train_all], [trials[i] for i in train_all], (4, 1), seed + 1
    )
    return {"train": train_all[train], "val": train_all[val], "test": test}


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
    }
    groups["per_bottle"] = defaultdict(list)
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


def run_split(cfg: DictConfig, data: PreparedBottles, index: int, run_dir: Path) -> dict:
    split_dir = run_dir / f"split{index}"
    if (done := finished_metrics(split_dir, f"split {index}")) is not None:
        return done
    split_dir.mkdir(parents=True, exist_ok=True)
    seed = cfg.cv.seed + index
    lightning.seed_everything(seed, workers=True, verbose=False)
    rows = split_rows(data, cfg.target, seed)
    datamodule = BottleDataModule(
        data,
        rows,
        cfg.action.name,
        cfg.target,
        cfg.model.kind,
        batch_size=cfg.data.batch_size,
        num_workers=cfg.data.num_workers,
        pin_memory=cfg.data.pin_memory,
        seed=seed,
    )
    task = ContentsTask(datamodule.spec, model_options(cfg), cfg.optim.lr, cfg.optim.weight_decay)
    _, task = fit_and_select(cfg, task, datamodule, split_dir, monitor="val_acc")
    if task is None:
        return {}
    predictions = _predict(task.cpu(), datamodule)
    save_torch(split_dir / "predictions.pt", predictions)
    metrics = {"split": index, "train_clips": len(rows["train"]), "test_clips": len(rows["test"])}
    metrics |= split_metrics(predictions)
    write_json(split_dir / "metrics.json", metrics)
    log.info("split %d: test accuracy %.3f over %d examples", index, metrics["accuracy"], metrics["examples"])
    return metrics


def train_contents(cfg: DictConfig, run_dir: Path) -> dict:
    """Prepare the bottle data, run every configured split, write ``results.json``; returns the results."""
    if cfg.action is None:
        raise ValueError("task=contents needs an action: action=yaw|roll|pitch|shake|all")
    if cfg.cv.kind != "per_class":
        raise ValueError(f"task=contents splits 5:1 per class (cv=per_class), got cv.kind={cfg.cv.kind!r}")
    data = prepare_bottles(cfg)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json(run_dir / "skipped.json", [p.as_dict() for p in data.skipped])
    indices = list(range(cfg.cv.repeats)) if cfg.cv.folds is None else list(cfg.cv.folds)
    per_split = [run_split(cfg, data, i, run_dir) for i in indices]
    if not all(per_split):
        return {}
    values = np.array([s["accuracy"] for s in per_split])
    results = {
        "task": "contents",
        "model": cfg.model.name,
        "action": cfg.action.name,
        "target": cfg.target,
        "data": cfg.data.name,
        "classes": [str(c) for c in target_classes(cfg.target)],
        "folds": per_split,
        "accuracy": {"mean": float(values.mean()), "std": float(values.std()), "per_fold": values.tolist()},
    }
    for key in ("per_content", "per_bottle", "per_class"):
        names = per_split[0][key]
        results[key] = {n: float(np.mean([s[key].get(n, np.nan) for s in per_split])) for n in names}
    write_json(run_dir / "results.json", results)
    Console().print(
        f"[bold]{cfg.model.name} on {cfg.action.name} ({cfg.target}): accuracy "
        f"{100 * values.mean():.1f} +- {100 * values.std():.1f}% over {len(per_split)} split(s) -> {run_dir}"
    )
    return results
