"""Grounding examples: each scene's image with the distinct expressions of its instructions.

An instruction has two parts, each grounded on its own (Sec. 5.1): the object part ("the bottle with
capsule") and the place part ("the left bowl"). The expressions of a scene are its distinct parts; each
has the object the instruction means (``truth``) and the objects vision alone can tell it means
(``positives``): the truth for a visual expression, every bottle for a sound expression, since
identical bottles differ only in what they hold.

A batch holds whole scenes, each image passing the backbone once for all its expressions::

    {"images": uint8 [S, 3, H, W], "tokens": int64 [E, L] (0 pads), "lengths": int64 [E],
     "scene": int64 [E] (row of the expression's image in the batch), "right": float32 [E, K, 4]
     (positives' boxes in input pixels, zero-area padding), "n_right": int64 [E] (positives),
     "truth": float32 [E, 4], "expression": int64 [E] (index into `SceneDataModule.expressions`)}

Training draws ``expressions_per_scene`` of a scene's expressions each time it is seen and flips the scene
left-right (swapping the words "left" and "right") and top-bottom, each with probability 1/2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import Dataset

from mmnet.data.datamodule import FoldDataModule
from mmnet.data.scenes.instructions import VOCABULARY, resolve, tokenize
from mmnet.data.scenes.prepare import PreparedScenes
from mmnet.data.scenes.scene import KINDS
from mmnet.data.splits import Fold
from mmnet.spec import ModalitySpec, Spec

PAD, UNKNOWN = 0, 1
WORD_IDS = {word: i for i, word in enumerate(VOCABULARY)}
MIRRORED = {"left": "right", "right": "left"}


@dataclass(frozen=True)
class Expression:
    """One distinct instruction part of one scene.

    Attributes:
        scene: the scene's row in `PreparedScenes.scenes`.
        text: the part's words ("the left bowl").
        role: ``object`` or ``place``.
        truth: the id of the object it means.
        positives: the ids of the objects vision alone can tell it means.
        sound: whether only listening can single out ``truth`` among ``positives``.
    """

    scene: int
    text: str
    role: str
    truth: int
    positives: tuple[int, ...]
    sound: bool


def scene_expressions(data: PreparedScenes) -> list[Expression]:
    """Every distinct (scene, role, text) of the instructions, in scene then first-use order."""
    row_of = {s.id: i for i, s in enumerate(data.scenes)}
    seen: dict[tuple[int, str, str], Expression] = {}
    for ins in data.instructions:
        row = row_of[ins.scene]
        scene = data.scenes[row]
        for role, text, truth, sound in (
            ("object", ins.object_part, ins.target, ins.sound),
            ("place", ins.place_part, ins.place, False),
        ):
            key = (row, role, text)
            if key not in seen:
                positives = tuple(resolve(scene, text, use_contents=False)) if sound else (truth,)
                seen[key] = Expression(row, text, role, truth, positives, sound)
    return sorted(seen.values(), key=lambda e: e.scene)


def token_ids(text: str, mirrored: bool = False) -> list[int]:
    """The words' ids in `VOCABULARY` (unknown words: 1), with left and right swapped if ``mirrored``."""
    words = tokenize(text)
    if mirrored:
        words = [MIRRORED.get(w, w) for w in words]
    return [WORD_IDS.get(w, UNKNOWN) for w in words]


class SceneExamples(Dataset):
    """The scenes of one split, each with its expressions (a sample of them when ``per_scene`` is set)."""

    def __init__(
        self,
        data: PreparedScenes,
        rows: np.ndarray,
        expressions: list[Expression],
        per_scene: int | None,
        augment: bool,
    ) -> None:
        self.data, self.rows, self.expressions, self.per_scene, self.augment = (
            data,
            rows,
            expressions,
            per_scene,
            augment,
        )
        self.of_scene: dict[int, list[int]] = {}
        for i, e in enumerate(expressions):
            self.of_scene.setdefault(e.scene, []).append(i)

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, i: int) -> dict:
        row = int(self.rows[i])
        chosen = self.of_scene.get(row, [])
        if self.per_scene is not None and len(chosen) > self.per_scene:
            chosen = sorted(np.random.choice(chosen, self.per_scene, replace=False).tolist())  # noqa: NPY002
        flip_x = self.augment and np.random.random() < 0.5  # noqa: NPY002
        flip_y = self.augment and np.random.random() < 0.5  # noqa: NPY002
        image = self.data.images[row]
        _, height, width = image.shape
        sx, sy = self.data.scales[row]
        scene = self.data.scenes[row]

        def box(object_id: int) -> np.ndarray:
            x1, y1, x2, y2 = scene.object(object_id).box
            b = np.array([x1 / sx, y1 / sy, x2 / sx, y2 / sy], dtype=np.float32)
            if flip_x:
                b[[0, 2]] = width - b[[2, 0]]
            if flip_y:
                b[[1, 3]] = height - b[[3, 1]]
            return b

        if flip_x:
            image = image[:, :, ::-1]
        if flip_y:
            image = image[:, ::-1, :]
        picked = [self.expressions[j] for j in chosen]
        return {
            "image": torch.from_numpy(np.ascontiguousarray(image)),
            "tokens": [torch.tensor(token_ids(e.text, flip_x)) for e in picked],
            "right": [torch.from_numpy(np.stack([box(p) for p in e.positives])) for e in picked],
            "truth": [torch.from_numpy(box(e.truth)) for e in picked],
            "expression": chosen,
        }


def collate(items: list[dict]) -> dict:
    tokens = [t for it in items for t in it["tokens"]]
    right = [r for it in items for r in it["right"]]
    lengths = torch.tensor([len(t) for t in tokens], dtype=torch.long)
    padded = torch.zeros(len(tokens), int(lengths.max()) if len(tokens) else 1, dtype=torch.long)
    for e, t in enumerate(tokens):
        padded[e, : len(t)] = t
    boxes = torch.zeros(len(right), max((len(r) for r in right), default=1), 4)
    for e, r in enumerate(right):
        boxes[e, : len(r)] = r
    return {
        "images": torch.stack([it["image"] for it in items]),
        "tokens": padded,
        "lengths": lengths,
        "scene": torch.tensor([s for s, it in enumerate(items) for _ in it["tokens"]], dtype=torch.long),
        "right": boxes,
        "n_right": torch.tensor([len(r) for r in right], dtype=torch.long),
        "truth": torch.stack([t for it in items for t in it["truth"]]) if right else torch.zeros(0, 4),
        "expression": torch.tensor([j for it in items for j in it["expression"]], dtype=torch.long),
    }


class SceneDataModule(FoldDataModule):
    """Train, validation and test scenes of one split by scene.

    Args:
        data: the prepared scenes.
        fold: the split (rows into ``data.scenes``).
        per_scene: expressions drawn from a training scene each time it is seen (validation and test
            scenes give all theirs).
        augment: flip training scenes (left-right with the words swapped, and top-bottom).
        batch_size: scenes per batch; num_workers, pin_memory, seed: the loaders'.
    """

    def __init__(
        self,
        data: PreparedScenes,
        fold: Fold,
        per_scene: int = 8,
        augment: bool = True,
        batch_size: int = 8,
        num_workers: int = 0,
        pin_memory: bool = False,
        seed: int = 0,
    ) -> None:
        super().__init__(batch_size, num_workers, pin_memory, seed, collate=collate)
        self.data, self.fold, self.per_scene, self.augment = data, fold, per_scene, augment
        self.expressions = scene_expressions(data)

    def build_splits(self) -> dict[str, SceneExamples]:
        return {
            "train": SceneExamples(
                self.data, self.fold.train, self.expressions, self.per_scene, self.augment
            ),
            "val": SceneExamples(self.data, self.fold.val, self.expressions, None, False),
            "test": SceneExamples(self.data, self.fold.test, self.expressions, None, False),
        }

    def training_boxes(self) -> np.ndarray:
        """``[N, 2]`` widths and heights (input pixels) of every object of the training scenes."""
        shapes = []
        for row in self.fold.train:
            sx, sy = self.data.scales[row]
            for o in self.data.scenes[row].objects:
                x1, y1, x2, y2 = o.box
                shapes.append(((x2 - x1) / sx, (y2 - y1) / sy))
        return np.asarray(shapes, dtype=np.float32)

    @property
    def spec(self) -> Spec:
        """The object kinds, the ``image`` (uint8 ``[3, H, W]``) and ``text`` (token ids) streams, and
        the vocabulary the ids index."""
        _, _, height, width = self.data.images.shape
        modalities = {
            "image": ModalitySpec((3, height, width), dtype="uint8"),
            "text": ModalitySpec((None,), dtype="int64"),
        }
        return Spec("grounding", "recording", KINDS, modalities, vocabulary=VOCABULARY)
