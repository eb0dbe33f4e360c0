"""Evaluation metrics."""

from mmnet.metrics.segmentation import (
    OVERLAPS,
    SegmentationScores,
    confusion,
    edit_score,
    f1_at,
    frame_accuracy,
    segments,
)

__all__ = [
    "OVERLAPS",
    "SegmentationScores",
    "confusion",
    "edit_score",
    "f1_at",
    "frame_accuracy",
    "segments",
]
