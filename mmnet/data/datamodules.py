"""Datasets and LightningDataModules over a :class:`~mmnet.data.featureset.FeatureSet`.

A sample is a dict keyed by modality (only those present and requested), plus its label and provenance:

- ``vision``: uint8 ``[T, 3, H, W]``, raw pixels (the model normalises on device with the published stats);
- ``audio``: float32 ``[2, F, Ta]``, log-mel and delta, standardised per (channel, mel band);
- ``haptic``: float32 ``[J, Th]``, joint torques, standardised per joint;
- ``label``: int64 ``[]`` class index into ``FeatureSet.classes``;
- ``object``: str, ``execution``: int (1-based), ``index``: int (row in the FeatureSet).

The default collate stacks these into ``[B, ...]`` tensors (``object`` becomes a list of B names).
"""

from __future__ import annotations

import mmap
import random
from collections.abc import Sequence
from dataclasses import dataclass, field

import lightning
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from mmnet.data.featureset import FeatureSet
from mmnet.data.splits import Fold

VISION = "vision"
"""The image modality: uint8 pixels, per-RGB-channel stats, normalised by the model rather than here."""

STD_FLOOR = 1e-6
"""Smallest standard deviation used, so that a constant band or joint does not divide by zero."""


@dataclass
class Normalizer:
    """Per-channel statistics of the training rows.

    Attributes:
        mean: modality -> mean, broadcastable against one example: ``audio`` ``[2, F, 1]`` (per channel and
            mel band), ``haptic`` ``[J, 1]`` (per joint), any other time-last modality ``[..., 1]``;
            ``vision`` ``[3]`` per RGB channel in [0, 1] units (pixels / 255).
        std: modality -> standard deviation, same shapes, at least ``STD_FLOOR``.
    """

    mean: dict[str, np.ndarray] = field(default_factory=dict)
    std: dict[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def fit(
        cls,
        features: FeatureSet,
        rows: np.ndarray,
        modalities: Sequence[str] | None = None,
        chunk_rows: int = 64,
    ) -> Normalizer:
        """Compute the statistics over ``rows``, reading ``chunk_rows`` rows at a time (memmaps stay on disk).

        Args:
            features: the feature set.
            rows: ``[N_train]`` int row indices: the training rows only, so that no statistic leaks from
                validation or test recordings.
            modalities: the modalities to fit; default all of ``features``.
            chunk_rows: rows read per step.

        Raises:
            ValueError: for no rows, a non-positive ``chunk_rows`` or an unknown modality.
        """
        rows = np.sort(np.asarray(rows, dtype=np.int64))
        if rows.size == 0:
            raise ValueError("Normalizer.fit got no training rows")
        if chunk_rows < 1:
            raise ValueError(f"chunk_rows must be >= 1, got {chunk_rows}")
        names = _check_modalities(features, modalities)
        chunks = [rows[i : i + chunk_rows] for i in range(0, rows.size, chunk_rows)]
        norm = cls()
        for name in names:
            array = features.arrays[name]
            fit_one = _fit_pixels if name == VISION else _fit_time_last
            mean, std = fit_one(array[chunk] for chunk in chunks)
            norm.mean[name], norm.std[name] = mean, np.maximum(std, STD_FLOOR)
        return norm

    def apply(self, modality: str, x: np.ndarray) -> np.ndarray:
        """Standardise one example ``x`` (``[2, F, Ta]`` audio, ``[J, Th]`` haptic) to float32."""
        return ((np.asarray(x, dtype=np.float64) - self.mean[modality]) / self.std[modality]).astype(
            np.float32
        )

    def as_dict(self) -> dict[str, dict[str, list]]:
        """Plain nested lists, ``{modality: {"mean": ..., "std": ...}}``, for checkpoints and JSON."""
        return {
            name: {"mean": self.mean[name].tolist(), "std": self.std[name].tolist()} for name in self.mean
        }

    @classmethod
    def from_dict(cls, stats: dict[str, dict[str, list]]) -> Normalizer:
        """The inverse of :meth:`as_dict`."""
        return cls(
            mean={name: np.asarray(s["mean"], dtype=np.float64) for name, s in stats.items()},
            std={name: np.asarray(s["std"], dtype=np.float64) for name, s in stats.items()},
        )


def _fit_pixels(chunks) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel mean and std in [0, 1] of uint8 ``[n, T, 3, H, W]`` chunks, summed exactly in integers."""
    total = np.zeros(3, dtype=np.int64)
    squares = np.zeros(3, dtype=np.int64)
    count = 0
    for x in chunks:
        x = np.asarray(x)
        if x.dtype != np.uint8 or x.ndim != 5 or x.shape[2] != 3:
            raise ValueError(
                f"vision must be uint8 [N, T, 3, H, W], got {x.dtype} rows of shape {x.shape[1:]}"
            )
        axes = (0, 1, 3, 4)
        total += x.sum(axis=axes, dtype=np.int64)
        squares += np.square(x, dtype=np.uint16).sum(axis=axes, dtype=np.int64)
        count += x.size // 3
    mean = total / count
    var = np.maximum(squares / count - mean**2, 0.0)
    return mean / 255.0, np.sqrt(var) / 255.0


def _fit_time_last(chunks) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std over rows and time (the last axis) of ``[n, ..., T]`` float chunks, keeping ``[..., 1]``.

    Chunks are merged with the pairwise update of Chan et al. (float64), which does not lose precision
    on large offsets such as log-mel in dB.
    """
    count, mean, m2 = 0, 0.0, 0.0
    for x in chunks:
        x = np.asarray(x, dtype=np.float64)
        axes = (0, x.ndim - 1)
        n = x.shape[0] * x.shape[-1]
        chunk_mean = x.mean(axis=axes, keepdims=True)
        chunk_m2 = np.square(x - chunk_mean).sum(axis=axes, keepdims=True)
        delta = chunk_mean - mean
        total = count + n
        mean = mean + delta * (n / total)
        m2 = m2 + chunk_m2 + np.square(delta) * (count * n / total)
        count = total
    return mean[0], np.sqrt(m2[0] / count)


def _check_modalities(features: FeatureSet, modalities: Sequence[str] | None) -> list[str]:
    names = list(features.modalities if modalities is None else modalities)
    missing = [m for m in names if m not in features.arrays]
    if missing or not names:
        raise ValueError(
            f"modalities {missing or names} are not in this feature set, which has {features.modalities}"
        )
    return names


class FeatureDataset(Dataset):
    """Recordings ``rows`` of a FeatureSet as sample dicts (keys and shapes in the module docstring).

    Args:
        features: the feature set; its arrays may be memory-mapped, and are read one row per sample.
        rows: ``[N]`` int row indices of the recordings in this split.
        normalizer: statistics fitted on the training rows; applied to every modality but vision.
        modalities: the modalities to return; default all of ``features``.

    Raises:
        ValueError: for an unknown modality, rows out of range, or a modality the normaliser lacks.
    """

    def __init__(
        self,
        features: FeatureSet,
        rows: np.ndarray,
        normalizer: Normalizer,
        modalities: Sequence[str] | None = None,
    ) -> None:
        self.modalities = _check_modalities(features, modalities)
        self.rows = np.asarray(rows, dtype=np.int64)
        if self.rows.ndim != 1 or (
            self.rows.size and not 0 <= self.rows.min() <= self.rows.max() < len(features)
        ):
            raise ValueError(f"rows must be a 1-D array of indices in [0, {len(features)})")
        unfitted = [m for m in self.modalities if m != VISION and m not in normalizer.mean]
        if unfitted:
            raise ValueError(
                f"the normalizer has no statistics for {unfitted}; it has {list(normalizer.mean)}"
            )
        self.normalizer = normalizer
        self.arrays = {m: features.arrays[m] for m in self.modalities}
        self.labels = features.labels
        self.objects = list(features.objects)
        self.executions = list(features.executions)

    def __len__(self) -> int:
        return int(self.rows.size)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor | str | int]:
        row = int(self.rows[i])
        sample: dict[str, torch.Tensor | str | int] = {}
        for name, array in self.arrays.items():
            x = np.array(array[row]) if name == VISION else self.normalizer.apply(name, array[row])
            sample[name] = torch.from_numpy(x)
        sample["label"] = torch.tensor(self.labels[row], dtype=torch.int64)
        sample["object"] = self.objects[row]
        sample["execution"] = int(self.executions[row])
        sample["index"] = row
        return sample

    def __getstate__(self) -> dict:
        # Workers started by spawn/forkserver unpickle the dataset: reopen memmaps there instead of
        # sending a copy of every array to every worker.
        state = self.__dict__.copy()
        state["arrays"] = {name: _MemmapRef.of(a) or a for name, a in self.arrays.items()}
        return state

    def __setstate__(self, state: dict) -> None:
        state["arrays"] = {
            n: a.open() if isinstance(a, _MemmapRef) else a for n, a in state["arrays"].items()
        }
        self.__dict__.update(state)


@dataclass(frozen=True)
class _MemmapRef:
    """How to reopen a whole-file memmap read-only (a view is pickled as data)."""

    filename: str
    dtype: np.dtype
    shape: tuple[int, ...]
    offset: int
    order: str

    @classmethod
    def of(cls, array: np.ndarray) -> _MemmapRef | None:
        if not isinstance(array, np.memmap) or not isinstance(array.base, mmap.mmap) or not array.filename:
            return None
        order = "C" if array.flags.c_contiguous else "F"
        return cls(array.filename, array.dtype, array.shape, array.offset, order)

    def open(self) -> np.memmap:
        return np.memmap(
            self.filename, self.dtype, mode="r", offset=self.offset, shape=self.shape, order=self.order
        )


def seed_worker(worker_id: int) -> None:
    """Seed numpy and ``random`` in a DataLoader worker from its torch seed (base seed + worker id)."""
    seed = torch.initial_seed() % 2**32
    np.random.seed(seed)  # noqa: NPY002 (the legacy global RNG is what augmentations in workers draw from)
    random.seed(seed)


class ExplorationDataModule(lightning.LightningDataModule):
    """Train/val/test loaders of one fold of exploration recordings (one behavior of CY101).

    Args:
        features: the feature set of one (dataset, behavior, feature config).
        fold: the fold's row indices; the normaliser is fitted on ``fold.train`` only.
        batch_size: examples per batch (the paper uses 5).
        num_workers: loader worker processes; 0 loads in the main process.
        pin_memory: pin batches for faster host-to-device copies.
        seed: seeds the training order (and worker seeds): the same seed gives the same batches.
        modalities: the modalities to load; default all of ``features``.

    Batches are dicts: ``vision`` uint8 ``[B, T, 3, H, W]``, ``audio`` float32 ``[B, 2, F, Ta]``,
    ``haptic`` float32 ``[B, J, Th]``, ``label`` int64 ``[B]``, ``object`` list of B str,
    ``execution`` and ``index`` int64 ``[B]``.
    """

    def __init__(
        self,
        features: FeatureSet,
        fold: Fold,
        batch_size: int = 5,
        num_workers: int = 0,
        pin_memory: bool = False,
        seed: int = 0,
        modalities: Sequence[str] | None = None,
    ) -> None:
        super().__init__()
        if batch_size < 1 or num_workers < 0:
            raise ValueError(
                f"batch_size must be >= 1 and num_workers >= 0, got {batch_size} and {num_workers}"
            )
        self.features = features
        self.fold = fold
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.pin_memory = pin_memory
        self.seed = seed
        self.modalities = _check_modalities(features, modalities)
        self.normalizer: Normalizer | None = None
        self.datasets: dict[str, FeatureDataset] = {}

    def setup(self, stage: str | None = None) -> None:
        """Fit the normaliser on the training rows (once) and build the three datasets."""
        normalizer = self._fitted()
        for split in ("train", "val", "test"):
            rows = getattr(self.fold, split)
            self.datasets[split] = FeatureDataset(self.features, rows, normalizer, self.modalities)

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)

    @property
    def spec(self) -> dict:
        """What a model needs to size itself, saved in checkpoints (fits the normaliser if not done yet).

        Returns:
            ``classes`` (names, label order), ``resolution`` (``"recording"``: one label per example),
            ``modalities`` (name -> ``shape`` of one example, ``dtype``, ``rate_hz`` of its time axis) and
            ``normalizer`` (:meth:`Normalizer.as_dict`).
        """
        rates = self.features.rates_hz
        return {
            "classes": list(self.features.classes),
            "resolution": "recording",
            "modalities": {
                name: {
                    "shape": list(self.features.arrays[name].shape[1:]),
                    "dtype": str(self.features.arrays[name].dtype),
                    "rate_hz": rates.get(name),
                }
                for name in self.modalities
            },
            "normalizer": self._fitted().as_dict(),
        }

    def _fitted(self) -> Normalizer:
        if self.normalizer is None:
            self.normalizer = Normalizer.fit(self.features, self.fold.train, self.modalities)
        return self.normalizer

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        if split not in self.datasets:
            self.setup()
        return DataLoader(
            self.datasets[split],
            batch_size=self.batch_size,
            shuffle=shuffle,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            worker_init_fn=seed_worker,
            generator=torch.Generator().manual_seed(self.seed),
            persistent_workers=self.num_workers > 0,
        )
