"""What a sorting run needs of its scenes: generated when synthetic and absent, read and validated, every
image resized once to the grounding model's input, and the split by scene.

The images are small (180 scenes at 256 x 192 are 27 MB), so they are decoded at every run rather than
cached; the split holds whole scenes, so no scene gives instructions to two of train, validation, test.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from omegaconf import DictConfig
from rich.progress import track

from mmnet.data.generation import generates
from mmnet.data.problems import Problem
from mmnet.data.scenes.instructions import Instruction
from mmnet.data.scenes.layout import load_scenes, read_image
from mmnet.data.scenes.scene import Scene
from mmnet.data.splits import Fold, random_splits
from mmnet.errors import ConfigError


@dataclass(frozen=True)
class PreparedScenes:
    """The valid scenes, their instructions, and the images at the model's input size.

    Attributes:
        root: the dataset's folder.
        scenes: sorted by id.
        instructions: in file order, only of ``scenes``.
        images: uint8 ``[N, 3, H, W]`` RGB, row ``i`` of ``scenes[i]``, resized (area interpolation).
        scales: float ``[N, 2]``: image pixels per input pixel in x and y (2.5 for 640 x 480 at 256 x 192).
        skipped: the scenes left out (``on_bad=skip``).
    """

    root: Path
    scenes: list[Scene]
    instructions: list[Instruction]
    images: np.ndarray
    scales: np.ndarray
    skipped: list[Problem]


def _ensure_synthetic(cfg: DictConfig) -> None:
    from mmnet.data.scenes.synth.generate import SceneSettings, generate

    settings = SceneSettings(seed=cfg.data.generate.seed, scenes=cfg.data.generate.scenes)
    generate(cfg.data.root, settings, workers=cfg.workers or None, progress=cfg.progress)


def check_input_size(width: int, height: int) -> None:
    """The model's input must be a multiple of 32 pixels each way (its deepest stage's stride)."""
    if width % 32 or height % 32 or width <= 0 or height <= 0:
        raise ConfigError(f"data.features.image_size={[width, height]}: expected positive multiples of 32")


def prepare_scenes(cfg: DictConfig) -> PreparedScenes:
    """Generate (synthetic data), read, validate and resize the configured scenes dataset."""
    if cfg.data.layout != "scenes":
        raise ConfigError(f"task=sort reads the scenes layout, but data.layout={cfg.data.layout!r}")
    width, height = cfg.data.features.image_size
    check_input_size(width, height)
    if generates(cfg.data):
        _ensure_synthetic(cfg)
    root = Path(cfg.data.root)
    scenes, instructions, skipped = load_scenes(root, on_bad=cfg.data.on_bad)
    if not scenes or not instructions:
        raise ValueError(
            f"{root}: no valid scenes with instructions (expected scenes/*.json and instructions.jsonl)"
        )
    images, scales = [], []
    for scene in track(scenes, description="scene images", disable=not cfg.progress):
        image = read_image(root, scene)
        images.append(cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA).transpose(2, 0, 1))
        scales.append((scene.width / width, scene.height / height))
    return PreparedScenes(
        root, scenes, instructions, np.stack(images), np.asarray(scales, dtype=np.float32), list(skipped)
    )


def split_scenes(data: PreparedScenes, test_fraction: float, val_fraction: float, seed: int) -> Fold:
    """One random split of the scenes (`mmnet.data.splits.random_splits`): rows into ``data.scenes``."""
    return random_splits([s.id for s in data.scenes], 1, test_fraction, val_fraction, seed)[0]
