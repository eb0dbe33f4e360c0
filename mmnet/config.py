"""Dataclass schemas behind the Hydra config groups, registered in Hydra's ConfigStore.

The top-level schema types every group, so a misspelt key (``data.roott=...``) fails naming the key.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING


@dataclass
class SynthConfig:
    """Settings of the synthetic generator that writes a missing dataset (`mmnet.data.synth`)."""

    seed: int = 0
    objects_per_category: int = 5
    trials: int = 5
    categories: list[str] | None = None


@dataclass
class FeaturesConfig:
    """Paper 002's pre-processing (`mmnet.data.features.ExplorationFeatures`)."""

    video_width: int = 120
    video_height: int = 90
    n_mels: int = 60
    n_fft: int = 1024
    hop_length: int = 512
    audio_frames_per_video_frame: int = 5
    haptic_rate_hz: float = 50.0


@dataclass
class DataConfig:
    """A dataset: which layout reader, where it lives, and how to treat bad input."""

    name: str = MISSING
    layout: str = "cy101"
    root: str = MISSING
    on_bad: str = "error"
    generate: SynthConfig | None = None
    features: FeaturesConfig = field(default_factory=FeaturesConfig)
    batch_size: int = 5
    num_workers: int = 0
    pin_memory: bool = False


@dataclass
class BehaviorConfig:
    """An exploratory behavior by the paper's name and its CY101 folder."""

    name: str = MISSING
    folder: str = MISSING


@dataclass
class CVConfig:
    """Cross-validation: ``kind`` object (CY101 object-based) or group; ``folds`` null runs all ``k``."""

    kind: str = "object"
    k: int = 5
    folds: list[int] | None = None


@dataclass
class TaskConfig:
    name: str = "categorize"


@dataclass
class TrainConfig:
    task: TaskConfig = field(default_factory=TaskConfig)
    data: DataConfig = field(default_factory=DataConfig)
    behavior: BehaviorConfig = field(default_factory=BehaviorConfig)
    cv: CVConfig = field(default_factory=CVConfig)
    seed: int = 0
    cache_dir: str = ".cache/features"
    workers: int = 0
    progress: bool = True


def register() -> None:
    """Register the schemas (idempotent); `train.py` and the tests call it before composing."""
    ConfigStore.instance().store(name="train_schema", node=TrainConfig)


register()
