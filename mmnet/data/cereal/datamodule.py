"""Whole cereal recordings as padded batches for the neural segmentation models.

An item is one recording: its standardised features (all object pairs in one view, see
`mmnet.data.cereal.views`) averaged over blocks of ``frame_stride`` 120 Hz frames, and the label of each
block's middle frame. Batches are dicts::

    {"features": float32 [B, T, D] (zero padding), "labels": int64 [B, T] (-1 padding),
     "lengths": int64 [B], "id": list[str]}

The `~mmnet.spec.Spec` tells the model the columns of each modality, the classes and the network's
frame rate; it is saved in every checkpoint.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from mmnet.data.cereal.features import RecordingFeatures
from mmnet.data.cereal.views import FrameScalers, ViewSpec, views
from mmnet.data.datamodule import FoldDataModule
from mmnet.data.splits import Fold
from mmnet.errors import ConfigError
from mmnet.spec import ModalitySpec, Spec

FEATURE_RATE_HZ = 120.0


def pool_frames(x: np.ndarray, labels: np.ndarray, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Average ``[T, D]`` features over blocks of ``stride`` frames; each block takes the label of its
    middle frame. A last block shorter than ``stride`` is completed by repeating the recording's last frame
    before averaging (edge padding, so it leans towards that frame). Returns ``[ceil(T / stride), D]``
    and its labels."""
    if stride == 1:
        return x, labels
    n = len(x)
    blocks = -(-n // stride)
    padded = np.concatenate([x, np.repeat(x[-1:], blocks * stride - n, axis=0)])
    pooled = padded.reshape(blocks, stride, -1).mean(axis=1)
    starts = np.arange(blocks) * stride
    middles = np.minimum(starts + np.minimum(stride, n - starts) // 2, n - 1)
    return pooled.astype(np.float32), labels[middles]


def unpool_labels(labels: np.ndarray, stride: int, n_frames: int) -> np.ndarray:
    """Per-block labels back to ``n_frames`` 120 Hz frames (each block's label repeated)."""
    return np.repeat(labels, stride)[:n_frames]


class RecordingSequences(Dataset):
    """The pooled feature sequences of some recordings."""

    def __init__(
        self, recordings: list[RecordingFeatures], spec: ViewSpec, scaler: FrameScalers, stride: int
    ) -> None:
        self.recordings = recordings
        self.items = [pool_frames(views(r, spec, scaler)[0], r.labels, stride) for r in recordings]

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict:
        x, y = self.items[i]
        return {"features": torch.from_numpy(x), "labels": torch.from_numpy(y), "id": self.recordings[i].id}


def collate(items: list[dict]) -> dict:
    lengths = torch.tensor([len(it["labels"]) for it in items])
    steps, dim = int(lengths.max()), items[0]["features"].shape[1]
    features = torch.zeros(len(items), steps, dim)
    labels = torch.full((len(items), steps), -1, dtype=torch.long)
    for b, it in enumerate(items):
        features[b, : lengths[b]] = it["features"]
        labels[b, : lengths[b]] = it["labels"]
    return {"features": features, "labels": labels, "lengths": lengths, "id": [it["id"] for it in items]}


class CerealDataModule(FoldDataModule):
    """Train, validation and test recordings of one fold; standardisation fitted on training frames.

    Args:
        recordings: every recording's features; ``fold``'s rows index them.
        fold: the fold.
        spec: the features the model sees (all object pairs in one view).
        classes: the class names in label order.
        frame_stride: 120 Hz feature frames averaged into one network step.
        batch_size, num_workers, pin_memory, seed: the loaders' (`~mmnet.data.datamodule.FoldDataModule`).

    Raises:
        ValueError: for a stride below 1 or a pair-specific view.
    """

    def __init__(
        self,
        recordings: list[RecordingFeatures],
        fold: Fold,
        spec: ViewSpec,
        classes: tuple[str, ...],
        frame_stride: int = 4,
        batch_size: int = 4,
        num_workers: int = 0,
        pin_memory: bool = False,
        seed: int = 0,
    ) -> None:
        super().__init__(batch_size, num_workers, pin_memory, seed, collate=collate)
        if frame_stride < 1:
            raise ConfigError(f"model.frame_stride must be >= 1, got {frame_stride}")
        if spec.pair_specific:
            raise ValueError("the neural models see all object pairs in one view (pair_specific=False)")
        self.fold, self.view_spec, self.stride, self.classes = fold, spec, frame_stride, tuple(classes)
        self.recordings = {
            split: [recordings[i] for i in getattr(fold, split)] for split in ("train", "val", "test")
        }
        self.scaler = FrameScalers.fit(self.recordings["train"])

    def build_splits(self) -> dict[str, RecordingSequences]:
        return {
            split: RecordingSequences(recs, self.view_spec, self.scaler, self.stride)
            for split, recs in self.recordings.items()
        }

    @property
    def spec(self) -> Spec:
        """Per-frame labels at the network's rate; each modality's columns of the feature matrix."""
        n_pairs = len(self.recordings["train"][0].pairs)
        view = self.view_spec
        audio = view.audio_coefficients if "audio" in view.modalities else 0
        pose = len(view.pose_columns) * n_pairs if "pose" in view.modalities else 0
        rate = FEATURE_RATE_HZ / self.stride
        modalities, start = {}, 0
        for name, width in (("audio", audio), ("pose", pose)):
            if width:
                modalities[name] = ModalitySpec((None, width), rate, columns=(start, start + width))
                start += width
        return Spec("segmentation", "frame", self.classes, modalities, frame_rate_hz=rate)
