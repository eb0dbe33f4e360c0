"""What a segmentation model sees of a recording: the paper's feature subsets, per object pair, standardised.

A *view* is one ``[T, D]`` observation sequence. Audio is the first ``n`` HTK MFCC dims (a[1..n]); pose
is a combination of (d, theta, d_theta) for one object pair. With ``pair_specific`` (the paper's
training, section VI-A), a sub-action's model is trained on the features of the object pair it involves
(`ACTION_PAIR`; the garbage model on every pair, each its own sequence), and at test time every pair is a
view that every model scores. Without it, the pose features of all pairs are concatenated into one view,
pairs ordered by their object roles so that columns mean the same in every recording. Early fusion
concatenates the audio columns to each pose view (the paper's O_t = [a_t, d_t, ...]).

Standardisation (zero mean, unit variance per column) is fitted on training frames only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from mmnet.data.cereal.features import POSE_FEATURES, RecordingFeatures
from mmnet.data.cereal.layout import ACTION_PAIR, CLASSES, GARBAGE
from mmnet.data.cereal.pose_features import FEATURE_SETS
from mmnet.data.normalize import Standardizer
from mmnet.errors import ConfigError

MODALITIES = ("audio", "pose")


@dataclass(frozen=True)
class ViewSpec:
    """Which features a model observes.

    Attributes:
        modalities: a non-empty subset of ``("audio", "pose")``, in that order.
        audio_coefficients: n of a[1..n], 1..39.
        pose: a pose-pair combination (``d``, ``d+theta``, ``d+d_theta``, ``d+theta+d_theta``).
        pair_specific: one view per object pair (see the module docstring), else all pairs in one view.
    """

    modalities: tuple[str, ...]
    audio_coefficients: int = 5
    pose: str = "d"
    pair_specific: bool = True

    def __post_init__(self) -> None:
        if not self.modalities or any(m not in MODALITIES for m in self.modalities):
            raise ConfigError(f"model.modalities={list(self.modalities)}: expected a subset of {MODALITIES}")
        if not 1 <= self.audio_coefficients <= 39:
            raise ConfigError(
                f"data.features.audio_coefficients={self.audio_coefficients}: expected 1..39 (a[1..n])"
            )
        if self.pose not in FEATURE_SETS:
            raise ConfigError(f"data.features.pose={self.pose!r}: expected one of {sorted(FEATURE_SETS)}")

    @property
    def pose_columns(self) -> list[int]:
        return [POSE_FEATURES.index(name) for name in FEATURE_SETS[self.pose]]

    def only(self, modality: str) -> ViewSpec:
        """The same spec restricted to one modality (late fusion trains one model per modality)."""
        return ViewSpec((modality,), self.audio_coefficients, self.pose, self.pair_specific)


def _pair_order(recording: RecordingFeatures) -> list[int]:
    return sorted(range(len(recording.pairs)), key=lambda p: (recording.pair_roles[p], recording.pairs[p]))


def label_pairs(recording: RecordingFeatures, label: str) -> list[int]:
    """The pair indices a sub-action's model trains on: its object pair, or every pair for garbage.

    Raises:
        ValueError: when the recording has no pair of the sub-action's object roles.
    """
    if label == GARBAGE:
        return _pair_order(recording)
    pairs = [p for p in _pair_order(recording) if recording.pair_roles[p] == ACTION_PAIR[label]]
    if not pairs:
        raise ValueError(
            f"{recording.id}: no object pair with roles {ACTION_PAIR[label]} for {label!r} "
            f"(pairs: {recording.pairs})"
        )
    return pairs


class FrameScalers(NamedTuple):
    """The training frames' per-column statistics: ``audio`` over the 39 MFCC columns, ``pose`` over the
    pose-pair feature columns (all pairs pooled)."""

    audio: Standardizer
    pose: Standardizer

    @classmethod
    def fit(cls, recordings: list[RecordingFeatures]) -> FrameScalers:
        audio = np.concatenate([r.audio for r in recordings])
        pose = np.concatenate([r.pose.reshape(-1, r.pose.shape[-1]) for r in recordings])
        return cls(Standardizer.fit([audio]), Standardizer.fit([pose]))

    def standardized_audio(self, recording: RecordingFeatures, n: int) -> np.ndarray:
        """``[T, n]`` a[1..n] of ``recording``, standardised."""
        return self.audio.columns(slice(0, n))(recording.audio[:, :n])

    def standardized_pose(self, recording: RecordingFeatures, pair: int, columns: list[int]) -> np.ndarray:
        """``[T, len(columns)]`` pose features of one pair of ``recording``, standardised."""
        return self.pose.columns(columns)(recording.pose[:, pair, columns])

    def as_dict(self) -> dict:
        return {"audio": self.audio.as_dict(), "pose": self.pose.as_dict()}


def views(
    recording: RecordingFeatures, spec: ViewSpec, scaler: FrameScalers, label: str | None = None
) -> list[np.ndarray]:
    """The ``[T, D]`` observation sequences of ``recording`` (one per pair when pair-specific).

    Args:
        recording: the recording's features.
        spec: which features.
        scaler: the training standardisation.
        label: training a sub-action's model: only its pairs (pair-specific); None at test time: all pairs.
    """
    parts_audio = (
        [scaler.standardized_audio(recording, spec.audio_coefficients)] if "audio" in spec.modalities else []
    )
    if "pose" not in spec.modalities:
        return parts_audio
    columns = spec.pose_columns
    order = _pair_order(recording)
    if not spec.pair_specific:
        pose = np.concatenate([scaler.standardized_pose(recording, p, columns) for p in order], axis=1)
        return [np.concatenate([*parts_audio, pose], axis=1)]
    pairs = order if label is None else label_pairs(recording, label)
    return [
        np.concatenate([*parts_audio, scaler.standardized_pose(recording, p, columns)], axis=1) for p in pairs
    ]


def label_segments(labels: np.ndarray) -> list[tuple[int, int, int]]:
    """Maximal runs of one class: ``(class index, start, end)`` with ``end`` exclusive, garbage included."""
    change = np.flatnonzero(np.diff(labels)) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(labels)]])
    return [(int(labels[s]), int(s), int(e)) for s, e in zip(starts, ends, strict=True)]


def training_segments(
    recordings: list[RecordingFeatures],
    spec: ViewSpec,
    scaler: FrameScalers,
    min_frames: int = 3,
    classes: tuple[str, ...] = CLASSES,
) -> dict[int, list[np.ndarray]]:
    """Per class index (of ``classes``, the recordings' label order), the ``[T_i, D]`` sequences of its
    labelled segments (one per pair view).

    Segments shorter than ``min_frames`` (a state per frame of a 3-state left-to-right model) are left out.
    """
    out: dict[int, list[np.ndarray]] = {c: [] for c in range(len(classes))}
    for recording in recordings:
        per_label = {label: views(recording, spec, scaler, label) for label in classes}
        for c, start, end in label_segments(recording.labels):
            if end - start >= min_frames:
                out[c].extend(v[start:end] for v in per_label[classes[c]])
    return out
