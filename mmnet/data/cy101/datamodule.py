"""Datasets and LightningDataModules over a :class:`~mmnet.data.cy101.featureset.FeatureSet`.

A sample is a dict keyed by modality (only those present and requested), plus its label and provenance:

- ``vision``: uint8 ``[T, 3, H, W]``, raw pixels (the model normalises them on device with the
  per-channel statistics of the fold's training rows, `fit_normalizers`);
- ``audio``: float32 ``[2, F, Ta]``, log-mel and delta, standardised per (channel, mel band);
- ``haptic``: float32 ``[J, Th]``, joint torques, standardised per joint;
- ``label``: int64 ``[]`` class index into ``FeatureSet.classes``;
- ``object``: str, ``execution``: int (1-based), ``index``: int (row in the FeatureSet).

The default collate stacks these into ``[B, ...]`` tensors (``object`` becomes a list of B names).
"""

from __future__ import annotations

import mmap
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import Dataset

from mmnet.data.cy101.featureset import FeatureSet
from mmnet.data.datamodule import FoldDataModule
from mmnet.data.memmaps import copy_rows
from mmnet.data.normalize import Standardizer
from mmnet.data.splits import Fold
from mmnet.spec import ModalitySpec, Spec

VISION = "vision"
"""The image modality: uint8 pixels, per-RGB-channel stats, normalised by the model rather than here."""

Normalizers = dict[str, Standardizer]
"""modality -> its training statistics: ``audio`` ``[2, F, 1]`` (per channel and mel band), ``haptic``
``[J, 1]`` (per joint), ``vision`` ``[3]`` per RGB channel in [0, 1] units (pixels / 255)."""


def fit_normalizers(
    features: FeatureSet,
    rows: np.ndarray,
    modalities: Sequence[str] | None = None,
    chunk_rows: int = 64,
) -> Normalizers:
    """Per-channel statistics over ``rows``, reading ``chunk_rows`` rows at a time (memmapped pages are
    released once read: `mmnet.data.memmaps`).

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
        raise ValueError("fit_normalizers got no training rows")
    if chunk_rows < 1:
        raise ValueError(f"chunk_rows must be >= 1, got {chunk_rows}")
    chunks = [rows[i : i + chunk_rows] for i in range(0, rows.size, chunk_rows)]
    stats = {}
    for name in _check_modalities(features, modalities):
        array = features.arrays[name]
        if name == VISION:
            stats[name] = Standardizer.fit_pixels(copy_rows(array, chunk) for chunk in chunks)
        else:  # [n, ..., T]: over rows and time
            parts = (copy_rows(array, chunk) for chunk in chunks)
            stats[name] = Standardizer.fit(parts, axes=(0, array.ndim - 1))
    return stats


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
        normalizers: statistics fitted on the training rows; applied to every modality but vision.
        modalities: the modalities to return; default all of ``features``.

    Raises:
        ValueError: for an unknown modality, rows out of range, or a modality the normaliser lacks.
    """

    def __init__(
        self,
        features: FeatureSet,
        rows: np.ndarray,
        normalizers: Normalizers,
        modalities: Sequence[str] | None = None,
    ) -> None:
        self.modalities = _check_modalities(features, modalities)
        self.rows = np.asarray(rows, dtype=np.int64)
        if self.rows.ndim != 1 or (
            self.rows.size and not 0 <= self.rows.min() <= self.rows.max() < len(features)
        ):
            raise ValueError(f"rows must be a 1-D array of indices in [0, {len(features)})")
        unfitted = [m for m in self.modalities if m != VISION and m not in normalizers]
        if unfitted:
            raise ValueError(f"no normalizer statistics for {unfitted}; there are for {list(normalizers)}")
        self.normalizers = normalizers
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
            x = copy_rows(array, row)  # memmapped pages released once read (mmnet.data.memmaps)
            x = x if name == VISION else self.normalizers[name](x)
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


class ExplorationDataModule(FoldDataModule):
    """Train/val/test loaders of one fold of exploration recordings (one behavior of CY101).

    Args:
        features: the feature set of one (dataset, behavior, feature config).
        fold: the fold's row indices; the normalisers are fitted on ``fold.train`` only.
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
        super().__init__(batch_size, num_workers, pin_memory, seed)
        self.features = features
        self.fold = fold
        self.modalities = _check_modalities(features, modalities)
        self._normalizers: Normalizers | None = None

    def build_splits(self) -> dict[str, FeatureDataset]:
        normalizers = self.normalizers
        return {
            split: FeatureDataset(self.features, getattr(self.fold, split), normalizers, self.modalities)
            for split in ("train", "val", "test")
        }

    @property
    def normalizers(self) -> Normalizers:
        """The training rows' statistics (fitted on first use)."""
        if self._normalizers is None:
            self._normalizers = fit_normalizers(self.features, self.fold.train, self.modalities)
        return self._normalizers

    @property
    def spec(self) -> Spec:
        """Classes, each modality's example shape, dtype and rate, and the training statistics."""
        rates = self.features.rates_hz
        return Spec(
            problem="classification",
            resolution="recording",
            classes=tuple(self.features.classes),
            modalities={
                name: ModalitySpec(
                    shape=tuple(self.features.arrays[name].shape[1:]),
                    rate_hz=rates.get(name),
                    dtype=str(self.features.arrays[name].dtype),
                )
                for name in self.modalities
            },
            normalizer={name: s.as_dict() for name, s in self.normalizers.items()},
            preprocessing=preprocessing_of(self.features),
        )


def preprocessing_of(features: FeatureSet) -> dict:
    """What `mmnet.spec.Spec.preprocessing` records of a cached feature set: the raw layout, behavior,
    frame count, feature settings and version (``{}`` for a feature set made in memory, without them)."""
    meta = features.meta
    if not {"behavior", "n_frames", "settings", "feature_version"} <= meta.keys():
        return {}
    return {
        "dataset": "cy101",
        "behavior": meta["behavior"],
        "n_frames": int(meta["n_frames"]),
        "feature_version": int(meta["feature_version"]),
        "features": dict(meta["settings"]),
    }
