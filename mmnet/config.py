"""Dataclass schemas behind the Hydra config groups, registered in Hydra's ConfigStore.

The top-level schema types every group, so a misspelt key (``data.roott=...``) fails naming the key.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from mmnet.data.features import ExplorationFeatures


@dataclass
class SynthConfig:
    """Settings of the synthetic generator that writes a missing dataset (`mmnet.data.synth`)."""

    seed: int = 0
    objects_per_category: int = 5
    trials: int = 5
    categories: list[str] | None = None


@dataclass
class DataConfig:
    """A dataset: which layout reader, where it lives, and how to treat bad input."""

    name: str = MISSING
    layout: str = "cy101"
    root: str = MISSING
    on_bad: str = "error"
    generate: SynthConfig | None = None
    features: ExplorationFeatures = field(default_factory=ExplorationFeatures)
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
class VisionModelConfig:
    """TT-GRU over frames; ``in_factors`` null factors 3*H*W into ``len(hidden_factors)`` factors."""

    in_factors: list[int] | None = None
    hidden_factors: list[int] = field(default_factory=lambda: [4, 4, 4, 4])
    ranks: list[int] = field(default_factory=lambda: [1, 4, 4, 4, 1])
    dropout: float = 0.0


@dataclass
class CNNModelConfig:
    dropout: float = 0.0


@dataclass
class ModelConfig:
    """Encoders per modality and a fusion (`mmnet.models.classifier.build_classifier`).

    ``fusion`` holds ``name`` (single, early, late, learned, gated) and that fusion's options, which the
    builder checks by name.
    """

    name: str = "fusion"
    modalities: list[str] = field(default_factory=lambda: ["vision", "audio", "haptic"])
    vision: VisionModelConfig = field(default_factory=VisionModelConfig)
    audio: CNNModelConfig = field(default_factory=CNNModelConfig)
    haptic: CNNModelConfig = field(default_factory=CNNModelConfig)
    fusion: Any = field(default_factory=lambda: {"name": "learned"})


@dataclass
class OptimConfig:
    """Adam; weight decay is the L2 penalty and acts in every update."""

    lr: float = 1e-3
    weight_decay: float = 0.0
    label_smoothing: float = 0.0


@dataclass
class TrainerConfig:
    """Arguments of `lightning.Trainer` that runs each fold."""

    max_epochs: int = 5
    accelerator: str = "auto"
    devices: Any = 1
    strategy: str = "auto"
    precision: str = "32-true"
    deterministic: bool = True
    gradient_clip_val: float | None = None
    log_every_n_steps: int = 10
    limit_train_batches: float = 1.0


@dataclass
class EarlyStoppingConfig:
    enabled: bool = False
    patience: int = 10


@dataclass
class CallbacksConfig:
    early_stopping: EarlyStoppingConfig = field(default_factory=EarlyStoppingConfig)


@dataclass
class EvalConfig:
    """``time_steps`` interaction-time fractions (0.1 .. 1) at which test predictions are also saved."""

    time_steps: int = 10


@dataclass
class TaskConfig:
    name: str = "categorize"


@dataclass
class TrainConfig:
    task: TaskConfig = field(default_factory=TaskConfig)
    data: DataConfig = field(default_factory=DataConfig)
    behavior: BehaviorConfig = field(default_factory=BehaviorConfig)
    cv: CVConfig = field(default_factory=CVConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    callbacks: CallbacksConfig = field(default_factory=CallbacksConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    output_dir: str = "outputs/run"
    seed: int = 0
    cache_dir: str = ".cache/features"
    workers: int = 0
    progress: bool = True


def register() -> None:
    """Register the schemas (idempotent); `train.py` and the tests call it before composing."""
    ConfigStore.instance().store(name="train_schema", node=TrainConfig)


register()
