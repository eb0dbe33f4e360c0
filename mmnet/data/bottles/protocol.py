"""Train/test split, segment augmentation and targets of the bottle-contents task (paper section 7.1.1).

The paper: 11 contents at 1/4, 2/4 and 3/4 of the bottle's capacity and the empty bottle, each
manipulated 20 times by each of the four actions, a 6 s clip per manipulation; "we first divide the data
into the training and test set with a ratio of 5:1. Then to augment the data, we further divide each
audio clip into 5 segments uniformly. And then, with the augmented data, for each object, we randomly
select one segment from each action and concatenate segments from four actions to obtain a new combined
audio". What it leaves open is settled here as follows.

- Split unit (`mmnet.data.splits.split_per_class`): a *trial*, the ``(content, fill, trial)`` manipulation
  that recorded one clip per action (:attr:`ClipTable.trials`), so the four actions of a trial are always on
  the same side and an all-actions example can never mix training and test clips. Within each class
  the trials are shuffled (seeded) and ``round(n / 6)`` of them test, the rest train: exactly 5:1 when
  a class has a multiple of 6 trials (60 per content: 3 fills x 20).
- Segments (:func:`segments`): 5 contiguous parts with boundaries ``floor(i n / 5)``, covering the clip;
  equal when 5 divides its length, otherwise at most one frame (or sample) apart.
- Single-action examples (:func:`single_action_examples`): every segment of every clip of that action.
- All-actions examples (:func:`all_action_examples`): "for each object" is read as for each *bottle*,
  the same content *and* fill (a real query manipulates one bottle; mixing fills would make sounds no
  bottle makes), from any of its trials on the same side of the split (the paper draws from the
  segment pool, not per trial). Segments are concatenated in the robot's order yaw, roll, pitch, shake.
  Each round is a seeded random matching: each action's segments of the bottle are shuffled and the
  ``j``-th of each action form example ``j``, so a round uses every segment at most once (exactly once
  when all actions have as many) and gives as many examples as single-action data has per action.
- Targets: content (12 classes, the empty bottle one of them, :func:`content_label`) or content x fill
  (:func:`content_fill_label`). Table 3 reports the empty bottle with the same accuracy in all three
  capacity columns: the empty bottle has no fill level, so it is one class, ``("empty", None)``,
  whatever fill its clips carry, and the finer task has 11 x 3 + 1 = 34 classes
  (:func:`content_fill_classes`).

Everything takes plain metadata (:class:`ClipTable`) and per-clip lengths; features are looked up by
clip index (:func:`assemble`), so the same examples serve MFCC frames and waveform samples.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from mmnet.data.medicines import EMPTY

ACTION_ORDER = ("yaw", "roll", "pitch", "shake")
"""The order the robot performs the actions in (section 5.3), and of the parts of an all-actions example."""


@dataclass(frozen=True)
class ClipTable:
    """Metadata of the clips, one entry per clip (index ``i`` is clip ``i`` everywhere below).

    Attributes:
        content: Content of each clip's bottle (``"empty"`` for the empty bottle).
        fill: Fill level of each clip's bottle (any hashable, e.g. ``"1/4"``; ``None`` allowed).
        action: The action that produced each clip (``"yaw"``, ``"roll"``, ``"pitch"``, ``"shake"``).
        trial: Index of the manipulation of the bottle that recorded the clip, shared by its actions.

    Raises:
        ValueError: the columns differ in length, or a ``(content, fill, action, trial)`` repeats.
    """

    content: Sequence[str]
    fill: Sequence[Hashable]
    action: Sequence[str]
    trial: Sequence[int]

    def __post_init__(self) -> None:
        columns = {name: tuple(getattr(self, name)) for name in ("content", "fill", "action", "trial")}
        lengths = {name: len(column) for name, column in columns.items()}
        if len(set(lengths.values())) != 1:
            raise ValueError(f"content, fill, action, trial: need equal lengths, got {lengths}")
        for name, column in columns.items():
            object.__setattr__(self, name, column)
        keys = list(zip(*columns.values(), strict=True))
        if len(set(keys)) != len(keys):
            repeated = next(k for k in keys if keys.count(k) > 1)
            raise ValueError(f"trial: clip (content, fill, action, trial) = {repeated} appears twice")

    @classmethod
    def from_clips(cls, clips: Iterable) -> ClipTable:
        """Table of objects with ``content``, ``fill``, ``action`` and ``trial`` attributes (e.g. clips of
        :mod:`mmnet.data.bottles.layout`)."""
        clips = list(clips)
        return cls(*([getattr(c, name) for c in clips] for name in ("content", "fill", "action", "trial")))

    def __len__(self) -> int:
        return len(self.content)

    @property
    def bottles(self) -> list[tuple[str, Hashable]]:
        """``(content, fill)`` of each clip: the bottle identity."""
        return list(zip(self.content, self.fill, strict=True))

    @property
    def trials(self) -> list[tuple[str, Hashable, int]]:
        """``(content, fill, trial)`` of each clip: the split unit, shared by a trial's four actions."""
        return list(zip(self.content, self.fill, self.trial, strict=True))


@dataclass(frozen=True)
class Example:
    """One training or test example: parts of clips, concatenated in order.

    Attributes:
        parts: ``(clip index, slice of the clip's frames or samples)`` per part, in order (one part for a
            single-action example, one per action in :data:`ACTION_ORDER` for an all-actions one).
        bottle: ``(content, fill)`` of the bottle all parts come from.
    """

    parts: tuple[tuple[int, slice], ...]
    bottle: tuple[str, Hashable]


def segments(n_frames: int, k: int = 5) -> list[slice]:
    """``k`` contiguous segments covering ``n_frames`` frames (or samples): ``[floor(i n / k), floor((i + 1)
    n / k))`` for ``i < k``, equal when ``k`` divides ``n_frames``, else at most one frame apart.

    Raises:
        ValueError: ``k`` is not a positive integer or ``n_frames < k``.
    """
    if isinstance(k, bool) or int(k) != k or k < 1:
        raise ValueError(f"k: must be a positive integer, got {k!r}")
    if isinstance(n_frames, bool) or int(n_frames) != n_frames or n_frames < k:
        raise ValueError(f"n_frames: must be an integer >= k = {k}, got {n_frames!r}")
    bounds = [i * int(n_frames) // k for i in range(k + 1)]
    return [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


def _pool(table: ClipTable, indices: Iterable[int], lengths: Sequence[int]) -> list[int]:
    """Validated, sorted, distinct clip indices."""
    if len(lengths) != len(table):
        raise ValueError(f"lengths: expected {len(table)} entries (one per clip), got {len(lengths)}")
    pool = sorted({int(i) for i in indices})
    if pool and not 0 <= pool[0] <= pool[-1] < len(table):
        raise ValueError(f"indices: must lie in [0, {len(table)}), got {pool[0]} .. {pool[-1]}")
    return pool


def single_action_examples(
    table: ClipTable, indices: Iterable[int], lengths: Sequence[int], action: str, k: int = 5
) -> list[Example]:
    """Each of the ``k`` segments of each clip of ``action`` among ``indices``, by clip index then segment.

    Args:
        table: Clip metadata.
        indices: Clips of one side of the split (e.g. ``train`` of :func:`mmnet.data.splits.split_per_class`).
        lengths: Frames (or samples) of every clip of ``table``, ``[len(table)]``.
        action: The action whose clips are used.
        k: Segments per clip.

    Raises:
        ValueError: bad ``lengths``, ``indices`` or ``k``, or a clip shorter than ``k``.
    """
    bottles = table.bottles
    return [
        Example(((i, part),), bottles[i])
        for i in _pool(table, indices, lengths)
        if table.action[i] == action
        for part in segments(lengths[i], k)
    ]


def all_action_examples(
    table: ClipTable,
    indices: Iterable[int],
    lengths: Sequence[int],
    k: int = 5,
    rounds: int = 1,
    seed: int = 0,
    actions: Sequence[str] = ACTION_ORDER,
) -> list[Example]:
    """Combined examples: one random segment of each action of the same bottle, in ``actions`` order.

    Per bottle (in order of first appearance in ``indices``) and round, each action's ``(clip, segment)``
    pairs among ``indices`` are shuffled with ``np.random.default_rng(seed)``; example ``j`` takes the
    ``j``-th pair of every action, for ``j`` below the smallest action's count. Clips of other actions
    are ignored.

    Args:
        table: Clip metadata.
        indices: Clips of one side of the split; a trial's actions must be on the same side.
        lengths: Frames (or samples) of every clip of ``table``, ``[len(table)]``.
        k: Segments per clip.
        rounds: Independent random matchings per bottle.
        seed: Seed of the shuffles.
        actions: The actions to combine, in the order of the parts.

    Returns:
        ``rounds * min_a(segments of action a)`` examples per bottle, grouped by bottle then round.

    Raises:
        ValueError: bad ``lengths``, ``indices``, ``k`` or ``rounds``, repeated ``actions``, or a bottle
            among ``indices`` without clips of one of the ``actions``.
    """
    if isinstance(rounds, bool) or int(rounds) != rounds or rounds < 1:
        raise ValueError(f"rounds: must be a positive integer, got {rounds!r}")
    if not actions or len(set(actions)) != len(actions):
        raise ValueError(f"actions: expected distinct actions, got {actions!r}")
    bottles = table.bottles
    pairs: dict[tuple, dict[str, list[tuple[int, slice]]]] = {}
    for i in _pool(table, indices, lengths):
        if table.action[i] in actions:
            by_action = pairs.setdefault(bottles[i], {a: [] for a in actions})
            by_action[table.action[i]].extend((i, part) for part in segments(lengths[i], k))
    rng = np.random.default_rng(seed)
    examples = []
    for bottle, by_action in pairs.items():
        missing = [a for a in actions if not by_action[a]]
        if missing:
            raise ValueError(f"indices: bottle {bottle!r} has no clips of actions {missing}")
        n = min(len(p) for p in by_action.values())
        for _ in range(int(rounds)):
            orders = [rng.permutation(len(by_action[a]))[:n] for a in actions]
            examples.extend(
                Example(tuple(by_action[a][o[j]] for a, o in zip(actions, orders, strict=True)), bottle)
                for j in range(n)
            )
    return examples


def assemble(features: Sequence[np.ndarray], example: Example) -> np.ndarray:
    """The example's parts of per-clip arrays concatenated along the first axis.

    Args:
        features: Per-clip arrays indexed by clip, ``[T_i, ...]`` (MFCC frames ``[T_i, 21]`` or samples
            ``[N_i]``), the lengths the example's segments were cut from.
        example: The example.

    Returns:
        ``[sum of part lengths, ...]``, same dtype.
    """
    return np.concatenate([np.asarray(features[i])[part] for i, part in example.parts], axis=0)


def content_label(bottle: tuple[str, Hashable]) -> str:
    """The content target of a ``(content, fill)`` bottle (12 classes)."""
    return bottle[0]


def content_fill_label(bottle: tuple[str, Hashable]) -> tuple[str, Hashable]:
    """The content x fill target of a ``(content, fill)`` bottle: ``("empty", None)`` for the empty bottle
    whatever its fill, the bottle itself otherwise."""
    return (EMPTY, None) if bottle[0] == EMPTY else tuple(bottle)


def content_fill_classes(contents: Sequence[str], fills: Sequence[Hashable]) -> list[tuple[str, Hashable]]:
    """The content x fill classes: ``(c, f)`` for every non-empty content and fill, ``("empty", None)``
    in the empty bottle's place in ``contents`` (34 classes for 12 contents and 3 fills)."""
    return [cls for c in contents for cls in ([(EMPTY, None)] if c == EMPTY else [(c, f) for f in fills])]


def encode(labels: Iterable[Hashable], classes: Sequence[Hashable]) -> np.ndarray:
    """Class indices ``[N]`` int64 of ``labels`` in ``classes``.

    Raises:
        ValueError: ``classes`` repeats a class, or a label is not among them.
    """
    index = {c: i for i, c in enumerate(classes)}
    if len(index) != len(classes):
        raise ValueError(f"classes: expected distinct classes, got {list(classes)}")
    labels = list(labels)
    unknown = sorted({repr(label) for label in labels if label not in index})
    if unknown:
        raise ValueError(f"labels: not among the classes: {', '.join(unknown)}")
    return np.array([index[label] for label in labels], dtype=np.int64)
