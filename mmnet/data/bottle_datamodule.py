"""The bottle paper's examples as batches: single-action segments or all-actions concatenations.

Examples (`mmnet.data.bottle_protocol`): each 6 s clip is cut into 5 equal segments; a single-action
example is one segment of one clip of that action, an all-actions example one random segment of each of
the 4 actions of the same bottle, concatenated (yaw, roll, pitch, shake). The Bi-GRU sees MFCC frames,
standardised with statistics of the training clips; VGGish sees one 0.96 s log-mel patch per segment
(the segment's middle 96 frames), standardised likewise. Batches::

    {"x": float32 [B, T, 21] (bigru) or [B, P, 96, 64] (vggish), "lengths": int64 [B],
     "label": int64 [B], "bottle": list of (content, fill)}
"""

from __future__ import annotations

import lightning
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from mmnet.data.bottle_features import VGGISH_PATCH_FRAMES
from mmnet.data.bottle_prepare import PreparedBottles
from mmnet.data.bottle_protocol import (
    Example,
    all_action_examples,
    content_fill_classes,
    content_fill_label,
    content_label,
    encode,
    single_action_examples,
)
from mmnet.data.layouts.bottles import CONTENTS, FILLS

TARGETS = ("content", "content_fill")


def target_classes(target: str) -> list:
    """The class list of ``target``: 12 contents, or 34 content x fill classes (empty is one)."""
    if target == "content":
        return list(CONTENTS)
    if target == "content_fill":
        return content_fill_classes(CONTENTS, FILLS)
    raise ValueError(f"target={target!r}: expected one of {TARGETS}")


def target_label(target: str, bottle):
    return content_label(bottle) if target == "content" else content_fill_label(bottle)


def examples_for(data: PreparedBottles, rows: np.ndarray, action: str, kind: str, seed: int) -> list[Example]:
    """The examples of clips ``rows`` for ``action`` (or ``all``), cut from the ``kind``'s feature frames."""
    lengths = [len(a) for a in (data.mfcc if kind == "bigru" else data.log_mel)]
    if action == "all":
        return all_action_examples(data.table, rows, lengths, seed=seed)
    return single_action_examples(data.table, rows, lengths, action)


class BottleExamples(Dataset):
    def __init__(self, features, examples, labels, kind: str, mean: np.ndarray, std: np.ndarray) -> None:
        self.features, self.examples, self.labels, self.kind = features, examples, labels, kind
        self.mean, self.std = mean, std

    def __len__(self) -> int:
        return len(self.examples)

    def __getitem__(self, i: int) -> dict:
        example = self.examples[i]
        if self.kind == "bigru":
            x = np.concatenate([self.features[c][part] for c, part in example.parts])
        else:
            patches = []
            for c, part in example.parts:
                frames = self.features[c][part]
                start = max(0, (len(frames) - VGGISH_PATCH_FRAMES) // 2)
                patches.append(frames[start : start + VGGISH_PATCH_FRAMES])
            x = np.stack(patches)
        x = (x - self.mean) / self.std
        return {
            "x": torch.from_numpy(x.astype(np.float32)),
            "label": int(self.labels[i]),
            "bottle": example.bottle,
        }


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


class BottleDataModule(lightning.LightningDataModule):
    """Train, validation and test examples of one split; standardisation from the training clips."""

    def __init__(
        self,
        data: PreparedBottles,
        rows: dict[str, np.ndarray],
        action: str,
        target: str,
        kind: str,
        batch_size: int = 32,
        num_workers: int = 0,
        pin_memory: bool = False,
        seed: int = 0,
    ) -> None:
        super().__init__()
        if kind not in ("bigru", "vggish"):
            raise ValueError(f"model.kind={kind!r}: expected 'bigru' or 'vggish'")
        self.classes = target_classes(target)
        self.batch_size, self.num_workers, self.seed = batch_size, num_workers, seed
        self.pin_memory = pin_memory
        features = data.mfcc if kind == "bigru" else data.log_mel
        train_frames = np.concatenate([features[i] for i in rows["train"]])
        mean, std = train_frames.mean(0), np.maximum(train_frames.std(0), 1e-6)
        self.splits = {}
        for name, r in rows.items():
            examples = examples_for(data, r, action, kind, seed)
            labels = encode([target_label(target, e.bottle) for e in examples], self.classes)
            self.splits[name] = BottleExamples(features, examples, labels, kind, mean, std)

    @property
    def spec(self) -> dict:
        x = self.splits["train"][0]["x"]
        return {"classes": [str(c) for c in self.classes], "input_shape": list(x.shape[1:])}

    def _loader(self, name: str, shuffle: bool) -> DataLoader:
        return DataLoader(
            self.splits[name],
            batch_size=self.batch_size,
            shuffle=shuffle,
            collate_fn=collate,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            generator=torch.Generator().manual_seed(self.seed),
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", False)
