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
from functools import partial
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from rich.console import Console

from mmnet.data.cereal.prepare import PreparedCereal, prepare_cereal, summary
from mmnet.data.cereal.views import ViewSpec
from mmnet.errors import ConfigError
from mmnet.files import save_torch, write_json
from mmnet.metrics import SegmentationScores, confusion
from mmnet.tasks.folds import summarize
from mmnet.tasks.segment import hmm, neural

log = logging.getLogger(__name__)

SCORES = (
    "frame_accuracy",
    "edit",
    "f1@10",
    "f1@25",
    "f1@50",
    "isolated_accuracy",
    "isolated_average_accuracy",
)


def view_spec(cfg: DictConfig) -> ViewSpec:
    """The features the configured model observes."""
    return ViewSpec(
        modalities=tuple(m for m in ("audio", "pose") if m in cfg.model.modalities),
        audio_coefficients=cfg.data.features.audio_coefficients,
        pose=cfg.data.features.pose,
        pair_specific=bool(cfg.model.hmm.pair_specific) if cfg.model.kind == "hmm" else False,
    )


def segmentation_metrics(frames: list[dict], classes: tuple[str, ...], background: str) -> dict:
    """Frame accuracy, confusion, edit and F1@k over recordings ``{"true": [T], "pred": [T]}`` (the
    ``background`` class left out of the segmental scores)."""
    videos = [(np.asarray(f["pred"]), np.asarray(f["true"])) for f in frames]
    scores = SegmentationScores.from_videos(videos, background=classes.index(background)).as_dict()
    pred = np.concatenate([p for p, _ in videos])
    true = np.concatenate([t for _, t in videos])
    return {
        "frame_accuracy": scores["accuracy"] / 100.0,
        "edit": scores["edit"],
        "f1@10": scores["f1@10"],
        "f1@25": scores["f1@25"],
        "f1@50": scores["f1@50"],
        "frame_confusion": confusion(pred, true, len(classes)).tolist(),
    }


def isolated_metrics(isolated: dict, n_classes: int) -> dict:
    """Accuracy, the paper's average accuracy (the mean of the row-normalised confusion's diagonal over the
    classes tested: Table I's 0.73) and the confusion of the isolated (pre-segmented) classification."""
    true, pred = np.asarray(isolated["true"]), np.asarray(isolated["pred"])
    recalls = [float((pred[true == c] == c).mean()) for c in range(n_classes) if (true == c).any()]
    return {
        "isolated_accuracy": float((true == pred).mean()) if len(true) else float("nan"),
        "isolated_average_accuracy": float(np.mean(recalls)) if recalls else float("nan"),
        "isolated_confusion": confusion(pred, true, n_classes).tolist(),
        "isolated_segments": int(len(true)),
    }


def evaluate_predictions(predictions: dict, classes: tuple[str, ...], background: str) -> dict:
    """The scores of a fold's (or its validation's) ``predictions.pt`` contents."""
    out = segmentation_metrics(predictions["frames"], classes, background)
    if predictions.get("isolated") is not None:
        out |= isolated_metrics(predictions["isolated"], len(classes))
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


class SegmentJob:
    """The folds of the cereal recordings for one model (`mmnet.tasks.folds.FamilyJob`)."""

    name = "segment"

    def __init__(self, cfg: DictConfig) -> None:
        self.cfg = cfg
        self.data: PreparedCereal | None = None

    def prepare(self, run_dir: Path) -> list[int]:
        cfg = self.cfg
        self.data = data = prepare_cereal(cfg)
        info = summary(data)
        write_json(run_dir / "data_summary.json", info)
        write_json(run_dir / "skipped.json", info["skipped"])
        Console().print(
            f"{len(data.recordings)} recordings of {len(info['subjects'])} subjects, "
            f"{info['duration_s'] / 60:.1f} min; {len(data.folds)} fold(s) ({cfg.cv.kind})"
        )
        torch.manual_seed(cfg.seed)
        return [fold.index for fold in data.folds]

    def run_fold(self, index: int, fold_dir: Path) -> dict | None:
        """Train, select and test one fold."""
        cfg, data = self.cfg, self.data
        fold = next(f for f in data.folds if f.index == index)
        spec = view_spec(cfg)
        if cfg.model.kind == "hmm":
            pick = lambda rows: [data.recordings[i] for i in rows]  # noqa: E731
            val_predictions, predictions = hmm.fit_and_predict(
                cfg, spec, data.classes, pick(fold.train), pick(fold.val), pick(fold.test), fold_dir
            )
        elif cfg.model.kind == "neural":
            val_predictions, predictions = neural.fit_and_predict(cfg, spec, data, fold, fold_dir)
        else:
            raise ConfigError(f"model.kind={cfg.model.kind!r}: expected 'hmm' or 'neural'")
        if not predictions:  # non-zero ranks of a distributed run
            return None
        save_torch(fold_dir / "predictions.pt", as_tensors(predictions))
        scores = partial(evaluate_predictions, classes=data.classes, background=data.background)
        metrics = {
            "fold": fold.index,
            "test_groups": list(fold.test_groups),
            "val_groups": list(fold.val_groups),
            "train_groups": list(fold.train_groups),
            **scores(predictions),
            "val": {k: v for k, v in scores(val_predictions).items() if "confusion" not in k},
        }
        log.info(
            "fold %d: frame accuracy %.3f, edit %.1f, F1@25 %.1f, isolated accuracy %s",
            fold.index,
            metrics["frame_accuracy"],
            metrics["edit"],
            metrics["f1@25"],
            f"{metrics['isolated_accuracy']:.3f}" if "isolated_accuracy" in metrics else "-",
        )
        return metrics

    def results(self, per_fold: list[dict]) -> dict:
        cfg = self.cfg
        out: dict = {"classes": list(self.data.classes), "folds": per_fold, **summarize(per_fold, SCORES)}
        for key in ("frame_confusion", "isolated_confusion"):
            if all(key in f for f in per_fold):
                out[key] = np.mean([f[key] for f in per_fold], axis=0).tolist()
        return out | {
            "model": cfg.model.name,
            "data": cfg.data.name,
            "modalities": list(cfg.model.modalities),
            "cv": cfg.cv.kind,
            "features": OmegaConf.to_container(cfg.data.features),
        }

    def describe(self, results: dict) -> str:
        line = ", ".join(
            f"{key} {results[key]['mean']:.3f}"
            if key.endswith("accuracy")
            else f"{key} {results[key]['mean']:.1f}"
            for key in SCORES
            if key in results
        )
        return f"{self.cfg.model.name} ({'+'.join(self.cfg.model.modalities)}): {line}"
