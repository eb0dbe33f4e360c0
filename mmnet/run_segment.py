"""The segmentation job (``task=segment``): cross-validation of sub-action models on cereal recordings.

For each fold (subject-based by default, or the paper's random splits), train the configured model on
the training recordings, select on the validation recordings, and on the test recordings save:

- ``fold<k>/predictions.pt``: per test recording its id, subject, frame times and true and predicted
  frame labels (120 Hz); for the classical HMMs also the isolated classification of every labelled test
  segment (true class, per-class log-likelihoods);
- ``fold<k>/metrics.json``: frame accuracy and row-normalised confusion, segmental edit score and
  F1@{10,25,50} (the MS-TCN evaluation, garbage as background), isolated accuracy and confusion, and the
  same scores on the validation recordings.

``results.json`` holds per-fold values and mean +- std over folds. A fold whose metrics exist is reused
when the same command runs again on the same output folder; a neural fold interrupted mid-training
resumes from its ``last.ckpt``.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from rich.console import Console

from mmnet.data.cereal_prepare import PreparedCereal, prepare_cereal, summary
from mmnet.data.cereal_views import ViewSpec
from mmnet.data.layouts.cereal import CLASSES, GARBAGE
from mmnet.metrics import SegmentationScores, confusion
from mmnet.run import finished_metrics, save_torch, write_json

log = logging.getLogger(__name__)

BACKGROUND = CLASSES.index(GARBAGE)
SCORES = ("frame_accuracy", "edit", "f1@10", "f1@25", "f1@50", "isolated_accuracy")


def view_spec(cfg: DictConfig) -> ViewSpec:
    """The features the configured model observes."""
    return ViewSpec(
        modalities=tuple(m for m in ("audio", "pose") if m in cfg.model.modalities),
        audio_coefficients=cfg.data.features.audio_coefficients,
        pose=cfg.data.features.pose,
        pair_specific=bool(cfg.model.hmm.pair_specific) if cfg.model.kind == "hmm" else False,
    )


def segmentation_metrics(frames: list[dict]) -> dict:
    """Frame accuracy, confusion, edit and F1@k over recordings ``{"true": [T], "pred": [T]}``."""
    videos = [(np.asarray(f["pred"]), np.asarray(f["true"])) for f in frames]
    scores = SegmentationScores.from_videos(videos, background=BACKGROUND).as_dict()
    pred = np.concatenate([p for p, _ in videos])
    true = np.concatenate([t for _, t in videos])
    return {
        "frame_accuracy": scores["accuracy"] / 100.0,
        "edit": scores["edit"],
        "f1@10": scores["f1@10"],
        "f1@25": scores["f1@25"],
        "f1@50": scores["f1@50"],
        "frame_confusion": confusion(pred, true, len(CLASSES)).tolist(),
    }


def isolated_metrics(isolated: dict) -> dict:
    """Accuracy and row-normalised confusion of the isolated (pre-segmented) classification."""
    true, pred = np.asarray(isolated["true"]), np.asarray(isolated["pred"])
    return {
        "isolated_accuracy": float((true == pred).mean()) if len(true) else float("nan"),
        "isolated_confusion": confusion(pred, true, len(CLASSES)).tolist(),
        "isolated_segments": int(len(true)),
    }


def evaluate_predictions(predictions: dict) -> dict:
    out = segmentation_metrics(predictions["frames"])
    if predictions.get("isolated") is not None:
        out |= isolated_metrics(predictions["isolated"])
    return out


def as_tensors(obj):
    """``obj`` with every numpy array a tensor, so that ``torch.load(weights_only=True)`` reads it."""
    if isinstance(obj, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(obj))
    if isinstance(obj, dict):
        return {k: as_tensors(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [as_tensors(v) for v in obj]
    return obj


def run_fold(cfg: DictConfig, data: PreparedCereal, fold_index: int, run_dir: Path) -> dict:
    """Train, select and test one fold; reuse its metrics when it finished before."""
    fold = next(f for f in data.folds if f.index == fold_index)
    fold_dir = run_dir / f"fold{fold.index}"
    if (done := finished_metrics(fold_dir, f"fold {fold.index}")) is not None:
        return done
    fold_dir.mkdir(parents=True, exist_ok=True)
    train = [data.recordings[i] for i in fold.train]
    val = [data.recordings[i] for i in fold.val]
    test = [data.recordings[i] for i in fold.test]
    spec = view_spec(cfg)
    if cfg.model.kind == "hmm":
        from mmnet.tasks.hmm_recognizer import fit_and_predict

        val_predictions, predictions = fit_and_predict(cfg, spec, train, val, test, fold_dir)
    elif cfg.model.kind == "neural":
        from mmnet.tasks.segment_training import fit_and_predict

        val_predictions, predictions = fit_and_predict(cfg, spec, data, fold, fold_dir)
    else:
        raise ValueError(f"model.kind={cfg.model.kind!r}: expected 'hmm' or 'neural'")
    if not predictions:  # non-zero ranks of a distributed run
        return {}
    save_torch(fold_dir / "predictions.pt", as_tensors(predictions))
    metrics = {
        "fold": fold.index,
        "test_groups": list(fold.test_groups),
        "val_groups": list(fold.val_groups),
        **evaluate_predictions(predictions),
        "val": {k: v for k, v in evaluate_predictions(val_predictions).items() if "confusion" not in k},
    }
    write_json(fold_dir / "metrics.json", metrics)
    log.info(
        "fold %d: frame accuracy %.3f, edit %.1f, F1@25 %.1f, isolated accuracy %s",
        fold.index,
        metrics["frame_accuracy"],
        metrics["edit"],
        metrics["f1@25"],
        f"{metrics['isolated_accuracy']:.3f}" if "isolated_accuracy" in metrics else "-",
    )
    return metrics


def aggregate(per_fold: list[dict]) -> dict:
    out: dict = {"classes": list(CLASSES), "folds": per_fold}
    for key in SCORES:
        if all(key in f for f in per_fold):
            values = np.array([f[key] for f in per_fold], dtype=float)
            out[key] = {"mean": float(values.mean()), "std": float(values.std()), "per_fold": values.tolist()}
    for key in ("frame_confusion", "isolated_confusion"):
        if all(key in f for f in per_fold):
            out[key] = np.mean([f[key] for f in per_fold], axis=0).tolist()
    return out


def train_segmentation(cfg: DictConfig, run_dir: Path) -> dict:
    """Prepare the cereal data, run every configured fold, write ``results.json``; returns the results."""
    data = prepare_cereal(cfg)
    run_dir.mkdir(parents=True, exist_ok=True)
    info = summary(data)
    write_json(run_dir / "data_summary.json", info)
    write_json(run_dir / "skipped.json", info["skipped"])
    console = Console()
    console.print(
        f"{len(data.recordings)} recordings of {len(info['subjects'])} subjects, "
        f"{info['duration_s'] / 60:.1f} min; {len(data.folds)} fold(s) ({cfg.cv.kind})"
    )
    torch.manual_seed(cfg.seed)
    per_fold = [run_fold(cfg, data, fold.index, run_dir) for fold in data.folds]
    if not all(per_fold):
        return {}
    results = aggregate(per_fold) | {
        "task": "segment",
        "model": cfg.model.name,
        "data": cfg.data.name,
        "modalities": list(cfg.model.modalities),
        "features": OmegaConf.to_container(cfg.data.features),
    }
    write_json(run_dir / "results.json", results)
    line = ", ".join(
        f"{key} {results[key]['mean']:.3f}"
        if key.endswith("accuracy")
        else f"{key} {results[key]['mean']:.1f}"
        for key in SCORES
        if key in results
    )
    console.print(f"[bold]{cfg.model.name} ({'+'.join(cfg.model.modalities)}): {line} -> {run_dir}")
    return results
