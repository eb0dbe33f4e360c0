"""The bottle paper's examples as batches: single-action segments or all-actions concatenations.

Examples (`mmnet.data.bottles.protocol`): each 6 s clip is cut into 5 equal segments; a single-action
example is one segment of one clip of that action, an all-actions example one random segment of each of
the 4 actions of the same bottle, concatenated (yaw, roll, pitch, shake). The Bi-GRU sees MFCC frames,
standardised with statistics of the training clips (``features="mfcc"``); VGGish sees one 0.96 s log-mel
patch per segment (the segment's middle 96 frames), standardised likewise (``features="log_mel"``).
Batches::

    {"x": float32 [B, T, 21] (mfcc) or [B, P, 96, 64] (log_mel), "lengths": int64 [B],
     "label": int64 [B], "bottle": list of (content, fill)}
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from mmnet.data.bottles.features import VGGISH_PATCH_FRAMES, BottleMFCCSettings
from mmnet.data.bottles.prepare import PreparedBottles
from mmnet.data.bottles.protocol import (
    Example,
    all_action_examples,
    content_fill_classes,
    content_fill_label,
    content_label,
    encode,
    single_action_examples,
)
from mmnet.data.datamodule import FoldDataModule
from mmnet.data.medicines import CONTENTS, FILLS
from mmnet.data.normalize import Standardizer
from mmnet.errors import ConfigError
from mmnet.spec import ModalitySpec, Spec

TARGETS = ("content", "content_fill")
FEATURES = ("mfcc", "log_mel")
"""The feature streams of `mmnet.data.bottles.prepare.PreparedBottles` an example is cut from."""


def target_classes(target: str) -> list:
    """The class list of ``target``: 12 contents, or 34 content x fill classes (empty is one)."""
    if target == "content":
        return list(CONTENTS)
    if target == "content_fill":
        return content_fill_classes(CONTENTS, FILLS)
    raise ConfigError(f"target={target!r}: expected one of {TARGETS}")


def target_label(target: str, bottle):
    return content_label(bottle) if target == "content" else content_fill_label(bottle)


def examples_for(
    data: PreparedBottles, rows: np.ndarray, action: str, features: str, seed: int
) -> list[Example]:
    """The examples of clips ``rows`` for ``action`` (or ``all``), cut from the ``features``' frames."""
    lengths = [len(a) for a in getattr(data, features)]
    if action == "all":
        return all_action_examples(data.table, rows, lengths, seed=seed)
    return single_action_examples(data.table, rows, lengths, action)


class BottleExamples(Dataset):
    """Examples cut from the clips' feature frames, standardised with the training clips' statistics."""

    def __init__(
        self, frames: list[np.ndarray], examples: list[Example], labels, patches: bool, scaler: Standardizer
    ) -> None:
        self.frames, self.examples, self.labels, self.patches, self.scaler = (
            frames,
            examples,
            labels,
            patches,
            scaler,
        )

    def __len__(self) -> int:
        return len(self.examples)

    def __getitem__(self, i: int) -> dict:
        example = self.examples[i]
        if not self.patches:
            x = np.concatenate([self.frames[c][part] for c, part in example.parts])
        else:
            patches = []
            for c, part in example.parts:
                frames = self.frames[c][part]
                start = max(0, (len(frames) - VGGISH_PATCH_FRAMES) // 2)
                patches.append(frames[start : start + VGGISH_PATCH_FRAMES])
            x = np.stack(patches)
        return {"x": torch.from_numpy(self.scaler(x)), "label": int(self.labels[i]), "bottle": example.bottle}


def collate(items: list[dict]) -> dict:
    lengths = torch.tensor([len(it["x"]) for it in items])
    x = torch.zeros(len(items), int(lengths.max()), *items[0]["x"].shape[1:])
    for b, it in enumerate(items):
        x[b, : lengths[b]] = it["x"]
    return {
        "x": x,
        "lengths": lengths,
        "label": torch.tensor([it["label"] for it in items]),
        "bottle": [it["bottle"] for it in items],
    }


class BottleDataModule(FoldDataModule):
    """Train, validation and test examples of one split; standardisation from the training clips.

    Args:
        data: the prepared clips and their features.
        rows: ``train``, ``val`` and ``test`` clip rows.
        action: ``yaw``, ``roll``, ``pitch``, ``shake`` or ``all``.
        target: ``content`` or ``content_fill``.
        features: ``mfcc`` (the Bi-GRU's frames) or ``log_mel`` (VGGish's patches).
        batch_size, num_workers, pin_memory, seed: the loaders' (`~mmnet.data.datamodule.FoldDataModule`).
    """

    def __init__(
        self,
        data: PreparedBottles,
        rows: dict[str, np.ndarray],
        action: str,
        target: str,
        features: str,
        batch_size: int = 32,
        num_workers: int = 0,
        pin_memory: bool = False,
        seed: int = 0,
    ) -> None:
        super().__init__(batch_size, num_workers, pin_memory, seed, collate=collate)
        if features not in FEATURES:
            raise ValueError(f"features={features!r}: expected one of {FEATURES}")
        self.classes = target_classes(target)
        self.data, self.rows, self.action, self.target, self.features = data, rows, action, target, features
        self.frames = getattr(data, features)
        # float32 statistics, as the published contents tables were measured with
        self.scaler = Standardizer.fit(
            [np.concatenate([self.frames[i] for i in rows["train"]])], dtype=np.float32
        )

    def build_splits(self) -> dict[str, BottleExamples]:
        splits = {}
        for name, r in self.rows.items():
            examples = examples_for(self.data, r, self.action, self.features, self.seed)
            labels = encode([target_label(self.target, e.bottle) for e in examples], self.classes)
            splits[name] = BottleExamples(
                self.frames, examples, labels, self.features == "log_mel", self.scaler
            )
        return splits

    @property
    def spec(self) -> Spec:
        """The classes, and one example's ``audio`` stream: ``[T, 21]`` MFCC frames at 66.7 Hz (mfcc)
        or ``[P, 96, 64]`` log-mel patches (log_mel), ``None`` where the length varies."""
        self.setup()
        x = self.datasets["train"][0]["x"]
        rate = 1.0 / BottleMFCCSettings().hop_s if self.features == "mfcc" else None
        audio = ModalitySpec((None, *x.shape[1:]), rate)
        return Spec("classification", "recording", tuple(str(c) for c in self.classes), {"audio": audio})
