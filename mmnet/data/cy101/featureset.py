"""Preprocessed features of one (dataset, behavior, feature config): what the cache holds."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class FeatureSet:
    """Features of N recordings, row-aligned across modalities.

    Attributes:
        arrays: modality name -> array with N rows, memory-mapped when read from the cache:
            ``vision`` uint8 ``[N, T, 3, H, W]`` (T frames at 10 fps, H=90, W=120 by default);
            ``audio`` float32 ``[N, 2, F, Ta]`` (log-mel in dB and its delta, F=60 bands, Ta = 5 T);
            ``haptic`` float32 ``[N, J, Th]`` (J=7 joint torques in N m, Th = 5 T at 50 Hz).
            A behavior that lacks a modality (``look`` has vision only) has no key for it.
        objects: ``[N]`` object name of each row (``ball_base``).
        categories: ``[N]`` category of each row (``ball``).
        executions: ``[N]`` execution (trial) number of each row, 1-based.
        recording_ids: ``[N]`` recording id of each row (``ball_base/exec_1/shake``).
        classes: the sorted category names; a row's label is its category's position here.
        rates_hz: modality name -> frame rate of its time axis.
        meta: how the features were made (settings, versions), as saved beside the cache.
    """

    arrays: dict[str, np.ndarray]
    objects: list[str]
    categories: list[str]
    executions: list[int]
    recording_ids: list[str]
    classes: list[str]
    rates_hz: dict[str, float] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.objects)
        for name, column in (
            ("categories", self.categories),
            ("executions", self.executions),
            ("recording_ids", self.recording_ids),
        ):
            if len(column) != n:
                raise ValueError(
                    f"FeatureSet.{name} has {len(column)} rows, expected {n} (one per object row)"
                )
        for name, array in self.arrays.items():
            if array.shape[0] != n:
                raise ValueError(f"FeatureSet.arrays[{name!r}] has {array.shape[0]} rows, expected {n}")
        unknown = sorted(set(self.categories) - set(self.classes))
        if unknown:
            raise ValueError(f"FeatureSet categories {unknown} are not in classes {self.classes}")

    def __len__(self) -> int:
        return len(self.objects)

    @property
    def modalities(self) -> list[str]:
        return list(self.arrays)

    @property
    def labels(self) -> np.ndarray:
        """``[N]`` int64 class index of each row."""
        lookup = {c: i for i, c in enumerate(self.classes)}
        return np.array([lookup[c] for c in self.categories], dtype=np.int64)
