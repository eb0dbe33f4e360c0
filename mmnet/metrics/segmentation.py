"""Action segmentation metrics as the MS-TCN evaluation (Farha & Gall, CVPR 2019, ``eval.py``) computes them.

Per video, on frame-wise class ids ``[T]``:

- frame accuracy counts every frame, background included;
- segments are maximal runs of one label; segments of the background class (mmnet's 'garbage') are left
  out of the edit score and the F1 scores;
- edit score: ``(1 - levenshtein(P, G) / max(|P|, |G|)) * 100`` between the segment label sequences;
- F1@k: each predicted segment, in order, takes the ground-truth segment of its label with the highest
  IoU (the first of equal ones), matched or not; it is a true positive if that IoU is at least ``k`` and
  that segment is not matched yet (it becomes matched), else a false positive. Unmatched ground-truth
  segments are false negatives. Note that a prediction whose best segment is already matched is a false
  positive even if another unmatched segment of its label overlaps it enough.

Over videos (:class:`SegmentationScores`): accuracy is correct over all frames, the edit score is the
mean of the videos' scores, and TP, FP and FN are summed over the videos before
``F1 = 2 P R / (P + R) * 100`` (0 when there is no true positive, as MS-TCN's ``nan_to_num``).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

OVERLAPS = (0.1, 0.25, 0.5)
"""MS-TCN's IoU thresholds of the F1 scores."""

Segment = tuple[int, int, int]
"""``(label, start, end)``: frames ``start`` to ``end - 1`` have ``label``."""


def _labels(values, name: str) -> np.ndarray:
    labels = np.asarray(values)
    if labels.ndim != 1:
        raise ValueError(f"{name}: expected frame-wise labels [T], got shape {labels.shape}")
    if labels.size and not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(f"{name}: expected integer class ids, got dtype {labels.dtype}")
    return labels.astype(np.int64, copy=False)


def _same_length(pred: np.ndarray, gt: np.ndarray) -> None:
    if pred.shape != gt.shape:
        raise ValueError(f"pred, gt: lengths differ ({pred.size} and {gt.size} frames)")


def segments(labels, background: int | None = None) -> list[Segment]:
    """The runs of equal labels, ``(label, start, end)`` with ``end`` exclusive, without background runs.

    Args:
        labels: Frame-wise class ids ``[T]``.
        background: Class id whose segments are left out; ``None`` keeps all.
    """
    labels = _labels(labels, "labels")
    if labels.size == 0:
        return []
    boundaries = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    starts = np.concatenate([[0], boundaries])
    ends = np.concatenate([boundaries, [labels.size]])
    return [
        (int(labels[s]), int(s), int(e))
        for s, e in zip(starts, ends, strict=True)
        if background is None or labels[s] != background
    ]


def _levenshtein(a: list[int], b: list[int]) -> int:
    """Edit distance (insertions, deletions, substitutions of cost 1) between two sequences."""
    previous = np.arange(len(b) + 1)
    for i, x in enumerate(a, start=1):
        current = np.empty_like(previous)
        current[0] = i
        for j, y in enumerate(b, start=1):
            current[j] = min(previous[j] + 1, current[j - 1] + 1, previous[j - 1] + (x != y))
        previous = current
    return int(previous[-1])


def edit_score(pred, gt, background: int | None = None) -> float:
    """Normalised edit score of one video, in percent: 100 for the same segment label sequences.

    Args:
        pred: Predicted class ids ``[T]``.
        gt: Ground-truth class ids ``[T']``.
        background: Class id whose segments are left out.

    Returns:
        ``(1 - levenshtein / max(|P|, |G|)) * 100``; 100 when neither has a segment (MS-TCN divides by 0).
    """
    p = [label for label, _, _ in segments(_labels(pred, "pred"), background)]
    g = [label for label, _, _ in segments(_labels(gt, "gt"), background)]
    if not p and not g:
        return 100.0
    return (1.0 - _levenshtein(p, g) / max(len(p), len(g))) * 100.0


def f1_at(pred, gt, overlap: float, background: int | None = None) -> tuple[int, int, int]:
    """True positive, false positive and false negative segments of one video at an IoU threshold.

    Args:
        pred: Predicted class ids ``[T]``.
        gt: Ground-truth class ids ``[T']``.
        overlap: IoU threshold in (0, 1], e.g. 0.1, 0.25 or 0.5.
        background: Class id whose segments are left out.

    Returns:
        ``(tp, fp, fn)`` by MS-TCN's matching (module notes).
    """
    if not 0.0 < overlap <= 1.0:
        raise ValueError(f"overlap: must be in (0, 1], got {overlap}")
    truth = segments(_labels(gt, "gt"), background)
    g_label, g_start, g_end = (np.array([s[k] for s in truth], dtype=np.int64) for k in range(3))
    matched = np.zeros(len(truth), dtype=bool)
    tp = fp = 0
    for label, start, end in segments(_labels(pred, "pred"), background):
        intersection = np.minimum(end, g_end) - np.maximum(start, g_start)
        union = np.maximum(end, g_end) - np.minimum(start, g_start)
        iou = np.where(g_label == label, intersection / union, -np.inf)
        best = int(np.argmax(iou)) if iou.size else -1
        if best >= 0 and iou[best] >= overlap and not matched[best]:
            matched[best] = True
            tp += 1
        else:
            fp += 1
    return tp, fp, int(len(truth) - matched.sum())


def frame_accuracy(pred, gt) -> float:
    """Percentage of frames whose predicted class is the true one, background included.

    Args:
        pred: Predicted class ids ``[T]``.
        gt: Ground-truth class ids ``[T]``, ``T >= 1``.
    """
    pred, gt = _labels(pred, "pred"), _labels(gt, "gt")
    _same_length(pred, gt)
    if gt.size == 0:
        raise ValueError("gt: no frames")
    return float(np.mean(pred == gt) * 100.0)


def _f1(tp: int, fp: int, fn: int) -> float:
    if tp == 0:
        return 0.0
    precision, recall = tp / (tp + fp), tp / (tp + fn)
    return 2.0 * precision * recall / (precision + recall) * 100.0


@dataclass(frozen=True)
class SegmentationScores:
    """MS-TCN's scores over a set of videos, in percent.

    Attributes:
        accuracy: Correct frames over all frames of all videos.
        edit: Mean of the videos' edit scores.
        counts: IoU threshold to ``(tp, fp, fn)`` summed over the videos.
        n_videos: Number of videos.
    """

    accuracy: float
    edit: float
    counts: dict[float, tuple[int, int, int]]
    n_videos: int

    @classmethod
    def from_videos(
        cls, videos: Iterable[tuple[object, object]], background: int | None = None, overlaps=OVERLAPS
    ) -> SegmentationScores:
        """Score ``(pred [T], gt [T])`` class id pairs, one per video.

        Args:
            videos: Frame-wise predicted and true class ids of each video.
            background: Class id left out of the segments (edit, F1), counted for accuracy.
            overlaps: IoU thresholds of the F1 scores.
        """
        correct = total = 0
        edits: list[float] = []
        counts = {float(o): np.zeros(3, dtype=np.int64) for o in overlaps}
        for pred, gt in videos:
            pred, gt = _labels(pred, "pred"), _labels(gt, "gt")
            _same_length(pred, gt)
            correct += int(np.sum(pred == gt))
            total += gt.size
            edits.append(edit_score(pred, gt, background))
            for overlap, summed in counts.items():
                summed += f1_at(pred, gt, overlap, background)
        if total == 0:
            raise ValueError("videos: no frames to score")
        return cls(
            accuracy=correct / total * 100.0,
            edit=float(np.mean(edits)),
            counts={o: (int(c[0]), int(c[1]), int(c[2])) for o, c in counts.items()},
            n_videos=len(edits),
        )

    @property
    def f1(self) -> dict[float, float]:
        """IoU threshold to F1 of the summed counts, in percent."""
        return {overlap: _f1(*c) for overlap, c in self.counts.items()}

    def as_dict(self) -> dict[str, float]:
        """``{"accuracy", "edit", "f1@10", "f1@25", "f1@50"}`` (threshold in percent), for logging."""
        scores = {"accuracy": self.accuracy, "edit": self.edit}
        scores.update({f"f1@{round(o * 100)}": f for o, f in self.f1.items()})
        return scores


def confusion(pred, gt, n_classes: int, normalize: str | None = "true") -> np.ndarray:
    """Confusion matrix, rows the true class and columns the predicted one, ``[n_classes, n_classes]``.

    Args:
        pred: Predicted class ids ``[T]`` in ``[0, n_classes)``.
        gt: True class ids ``[T]`` in ``[0, n_classes)``, or -1 for padding frames, which are ignored.
        n_classes: Number of classes.
        normalize: ``"true"`` divides each row by its frame count (rows without frames stay 0);
            ``None`` returns frame counts.

    Returns:
        float64 matrix; with ``"true"`` each row with frames sums to 1.
    """
    pred, gt = _labels(pred, "pred"), _labels(gt, "gt")
    _same_length(pred, gt)
    if n_classes < 1:
        raise ValueError(f"n_classes: must be >= 1, got {n_classes}")
    if normalize not in ("true", None):
        raise ValueError(f"normalize: expected 'true' or None, got {normalize!r}")
    keep = gt != -1
    pred, gt = pred[keep], gt[keep]
    for name, labels in (("pred", pred), ("gt", gt)):
        if labels.size and (labels.min() < 0 or labels.max() >= n_classes):
            raise ValueError(f"{name}: class ids must be in [0, {n_classes}) (gt may be -1 for padding)")
    counts = np.bincount(gt * n_classes + pred, minlength=n_classes * n_classes).reshape(n_classes, n_classes)
    matrix = counts.astype(np.float64)
    if normalize == "true":
        support = matrix.sum(axis=1, keepdims=True)
        matrix = np.divide(matrix, support, out=np.zeros_like(matrix), where=support > 0)
    return matrix
