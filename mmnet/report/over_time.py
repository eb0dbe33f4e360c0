"""Accuracy as a function of interaction time (paper 002's Fig. 8), from ``probs_over_time``."""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Curve:
    """Accuracy at each truncation step.

    Attributes:
        time_s: ``[S]`` seconds of interaction seen at each step (mean over folds).
        accuracy: ``[S]`` accuracy in [0, 1], the unweighted mean over folds (as ``results.json`` does).
        per_fold: ``[K, S]`` each fold's accuracy.
    """

    time_s: np.ndarray
    accuracy: np.ndarray
    per_fold: np.ndarray


def step_accuracy(predictions: Mapping) -> np.ndarray:
    """``[S]`` accuracy of one fold's ``probs_over_time`` ``[N, S, C]`` against its ``labels`` ``[N]``."""
    probs = np.asarray(predictions["probs_over_time"])
    labels = np.asarray(predictions["labels"])
    if probs.ndim != 3 or probs.shape[0] != labels.shape[0]:
        raise ValueError(
            f"probs_over_time must be [N, S, C] with N = len(labels) = {labels.shape[0]}, got {probs.shape}"
        )
    return (probs.argmax(axis=-1) == labels[:, None]).mean(axis=0)


def accuracy_over_time(predictions_by_fold: Sequence[Mapping]) -> Curve:
    """Mean over folds of each step's accuracy.

    Args:
        predictions_by_fold: each fold's predictions (``probs_over_time``, ``labels``, ``time_s``).

    Raises:
        ValueError: for no folds, or folds with different numbers of steps.
    """
    if not predictions_by_fold:
        raise ValueError("accuracy_over_time needs at least one fold's predictions")
    per_fold = [step_accuracy(p) for p in predictions_by_fold]
    if len({a.shape for a in per_fold}) != 1:
        raise ValueError(f"folds have different numbers of time steps: {[a.shape[0] for a in per_fold]}")
    times = np.stack([np.asarray(p["time_s"], dtype=np.float64) for p in predictions_by_fold])
    per_fold = np.stack(per_fold)
    return Curve(time_s=times.mean(axis=0), accuracy=per_fold.mean(axis=0), per_fold=per_fold)


def curves_csv(curves: Mapping[str, Mapping[str, Curve]]) -> str:
    """``behavior,model,step,time_s,accuracy`` rows for ``curves[behavior][label]``."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["behavior", "model", "step", "time_s", "accuracy"])
    for behavior, by_label in curves.items():
        for label, curve in by_label.items():
            for step, (t, a) in enumerate(zip(curve.time_s, curve.accuracy, strict=True)):
                writer.writerow([behavior, label, step, f"{t:.4f}", f"{a:.6f}"])
    return out.getvalue()
