"""The one normaliser: per-channel mean and standard deviation fitted on training rows only.

Every datamodule fits a `Standardizer` on the training part of its fold and applies it to every split,
so that no statistic leaks from validation or test recordings. Statistics are merged chunk by chunk
with the pairwise update of Chan et al., so memory-mapped features are read a few rows at a time and
large offsets stay accurate (relative error about 1e-13 for log-mel in dB, 1e-8 for values of 1e6 with
1e-3 spread, where a sum of squares fails outright); a single chunk gives numpy's two-pass mean and std
to the bit.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

STD_FLOOR = 1e-6
"""Smallest standard deviation used, so that a constant band, joint or column does not divide by zero."""


@dataclass(frozen=True)
class Standardizer:
    """Mean and standard deviation broadcastable against one example (or a batch of its frames).

    Attributes:
        mean: the statistics' shape is a chunk's shape without its first (row) axis, the reduced axes
            kept as size 1: ``[2, F, 1]`` for ``[n, 2, F, T]`` audio chunks reduced over rows and time,
            ``[D]`` for ``[T, D]`` frame chunks reduced over frames.
        std: same shape, at least ``STD_FLOOR``.
    """

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(
        cls, chunks: Iterable[np.ndarray], axes: tuple[int, ...] = (0,), dtype: type = np.float64
    ) -> Standardizer:
        """Statistics over axis 0 and ``axes`` of every chunk, computed in ``dtype``.

        Args:
            chunks: arrays of the same shape but for axis 0 (rows or frames) and the reduced axes.
            axes: the axes each chunk is reduced over; axis 0 must be among them.
            dtype: the arithmetic's precision.

        Raises:
            ValueError: for no chunks, or ``axes`` without axis 0.
        """
        if 0 not in axes:
            raise ValueError(f"Standardizer.fit reduces over the row axis 0, got axes={axes}")
        count, mean, m2 = 0, 0.0, 0.0
        for x in chunks:
            x = np.asarray(x, dtype=dtype)
            n = int(np.prod([x.shape[a] for a in axes]))
            chunk_mean = x.mean(axis=axes, keepdims=True)
            chunk_m2 = np.square(x - chunk_mean).sum(axis=axes, keepdims=True)
            delta = chunk_mean - mean
            total = count + n
            mean = mean + delta * (n / total)
            m2 = m2 + chunk_m2 + np.square(delta) * (count * n / total)
            count = total
        if count == 0:
            raise ValueError("Standardizer.fit got no training rows")
        return cls(mean[0], np.maximum(np.sqrt(m2[0] / count), STD_FLOOR))

    @classmethod
    def fit_pixels(cls, chunks: Iterable[np.ndarray]) -> Standardizer:
        """Per-RGB-channel mean and std ``[3]`` in [0, 1] of uint8 ``[n, T, 3, H, W]`` chunks, summed
        exactly in integers (the model normalises pixels on the device with them).

        Raises:
            ValueError: for a chunk that is not uint8 ``[n, T, 3, H, W]``, or no chunks.
        """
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
        if count == 0:
            raise ValueError("Standardizer.fit_pixels got no training rows")
        mean = total / count
        var = np.maximum(squares / count - mean**2, 0.0)
        return cls(mean / 255.0, np.maximum(np.sqrt(var) / 255.0, STD_FLOOR))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """``(x - mean) / std`` as float32."""
        return ((x - self.mean) / self.std).astype(np.float32)

    def columns(self, index) -> Standardizer:
        """The statistics of some columns (the last axis): ``index`` a slice or a list of columns."""
        return Standardizer(self.mean[..., index], self.std[..., index])

    def as_dict(self) -> dict[str, list]:
        """``{"mean": ..., "std": ...}`` as nested lists, for checkpoints and JSON."""
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_dict(cls, stats: dict[str, list]) -> Standardizer:
        """The inverse of :meth:`as_dict`."""
        return cls(np.asarray(stats["mean"], dtype=np.float64), np.asarray(stats["std"], dtype=np.float64))
