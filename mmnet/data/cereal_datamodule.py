"""Whole cereal recordings as padded batches for the neural segmentation models.

An item is one recording: its standardised features (all object pairs in one view, see
`mmnet.data.cereal_views`) averaged over blocks of ``frame_stride`` 120 Hz frames, and the label of each
block's middle frame. Batches are dicts::

    {"features": float32 [B, T, D] (zero padding), "labels": int64 [B, T] (-1 padding),
     "lengths": int64 [B], "id": list[str]}

The spec (`spec`) tells the model its input size, the columns of each modality, the classes and the
network's frame rate; it is saved in every checkpoint.
"""

from __future__ import annotations

import lightning
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from mmnet.data.cereal_features import RecordingFeatures
from mmnet.data.cereal_views import Standardizer, ViewSpec, views
from mmnet.data.layouts.cereal import CLASSES
from mmnet.data.splits import Fold

FEATURE_RATE_HZ = 120.0


def pool_frames(x: np.ndarray, labels: np.ndarray, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Average ``[T, D]`` features over blocks of ``stride`` frames (the last block may be shorter);
    each block takes the label of its middle frame. Returns ``[ceil(T / stride), D]`` and its labels."""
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
        self, recordings: list[RecordingFeatures], spec: ViewSpec, scaler: Standardizer, stride: int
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


class CerealDataModule(lightning.LightningDataModule):
    """Train, validation and test recordings of one fold; standardisation fitted on training frames."""

    def __init__(
        self,
        recordings: list[RecordingFeatures],
        fold: Fold,
        spec: ViewSpec,
        frame_stride: int = 4,
        batch_size: int = 4,
        num_workers: int = 0,
        pin_memory: bool = False,
        seed: int = 0,
    ) -> None:
        super().__init__()
        if frame_stride < 1:
            raise ValueError(f"model.frame_stride must be >= 1, got {frame_stride}")
        if spec.pair_specific:
            raise ValueError("the neural models see all object pairs in one view (pair_specific=False)")
        self.fold, self.view_spec, self.stride = fold, spec, frame_stride
        self.batch_size, self.num_workers, self.pin_memory, self.seed = (
            batch_size,
            num_workers,
            pin_memory,
            seed,
        )
        pick = lambda rows: [recordings[i] for i in rows]  # noqa: E731
        self.train_recordings, self.val_recordings = pick(fold.train), pick(fold.val)
        self.test_recordings = pick(fold.test)
        self.scaler = Standardizer.fit(self.train_recordings)
        self.splits = {
            name: RecordingSequences(recs, spec, self.scaler, frame_stride)
            for name, recs in (
                ("train", self.train_recordings),
                ("val", self.val_recordings),
                ("test", self.test_recordings),
            )
        }

    @property
    def spec(self) -> dict:
        """The model's contract: classes, input size, each modality's columns, frame rate (Hz)."""
        n_pairs = len(self.train_recordings[0].pairs)
        audio = self.view_spec.audio_coefficients if "audio" in self.view_spec.modalities else 0
        pose = len(self.view_spec.pose_columns) * n_pairs if "pose" in self.view_spec.modalities else 0
        columns, start = {}, 0
        for name, width in (("audio", audio), ("pose", pose)):
            if width:
                columns[name] = [start, start + width]
                start += width
        return {
            "classes": list(CLASSES),
            "in_features": start,
            "modality_columns": columns,
            "frame_rate_hz": FEATURE_RATE_HZ / self.stride,
            "frame_stride": self.stride,
        }

    def _loader(self, name: str, shuffle: bool) -> DataLoader:
        generator = torch.Generator().manual_seed(self.seed)
        return DataLoader(
            self.splits[name],
            batch_size=self.batch_size,
            shuffle=shuffle,
            collate_fn=collate,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            generator=generator,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)
