"""Cross-validation folds that keep whole groups (objects, subjects) out of training.

Object-based k-fold for CY101 (Tatiya & Sinapov, ICRA 2019), :func:`object_folds`:

- every category has exactly ``k`` objects (5 in CY101); sort each category's objects alphabetically;
- fold ``i`` **tests** the ``i``-th object of every category (fold 0 tests ``ball_base``,
  ``basket_cylinder``, ..., ``weight_1``: the published fold lists);
- fold ``i`` **validates** on the ``((i + 1) mod k)``-th object of every category, so that each object
  is the validation object of exactly one fold and the test object of exactly one other;
- the remaining ``k - 2`` objects of every category train (3 of 5 in CY101).

The paper trains on all 4 non-test objects and has no validation split; its public code picks what it
reports on the test fold. Here model selection (early stopping, best checkpoint) sees only the
validation object, so a test object is never seen in training or model selection. The paper's own
setting, :func:`without_validation` (``cv.validation=none``), trains on the 4 non-test objects for a
fixed number of epochs and keeps the last checkpoint: nothing is selected, so nothing sees the test fold.

Group k-fold for other datasets (subjects of the cereal recordings), :func:`group_folds`: the sorted
distinct groups are dealt round-robin to ``k`` fold-groups (group ``j`` goes to fold-group ``j mod k``);
fold ``i`` tests fold-group ``i``, validates on fold-group ``(i + 1) mod k`` and trains on the rest.

Random splits for the cereal paper's protocol ("executed 10 times by randomizing the training and testing
data set and the results are averaged"), :func:`random_splits`: split ``i`` draws, with a generator seeded
by ``(seed, i)``, a random ``test_fraction`` of the recordings to test and a random ``val_fraction`` of the
rest to validate; recordings, not subjects, are the unit, so a subject may appear in training and test.

Rows are recordings: a group appears on as many rows as it has recordings (executions, trials), and
all rows of a group fall in the same split.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np

from mmnet.errors import ConfigError


@dataclass(frozen=True)
class Fold:
    """One round of cross-validation.

    Attributes:
        index: the fold number, 0-based.
        train: ``[N_train]`` sorted int row indices of the training recordings.
        val: ``[N_val]`` sorted int row indices of the validation recordings (model selection).
        test: ``[N_test]`` sorted int row indices of the test recordings.
        train_groups: sorted names of the groups (objects, subjects) on the training rows.
        val_groups: sorted names of the validation groups.
        test_groups: sorted names of the test groups.
    """

    index: int
    train: np.ndarray
    val: np.ndarray
    test: np.ndarray
    train_groups: tuple[str, ...]
    val_groups: tuple[str, ...]
    test_groups: tuple[str, ...]

    def __post_init__(self) -> None:
        splits = {"train": self.train, "val": self.val, "test": self.test}
        for name, rows in splits.items():
            if rows.ndim != 1 or not np.issubdtype(rows.dtype, np.integer):
                raise ValueError(
                    f"Fold {self.index}: {name} must be a 1-D integer array, got "
                    f"{rows.dtype} of shape {rows.shape}"
                )
            if rows.size and np.any(np.diff(rows) <= 0):
                raise ValueError(f"Fold {self.index}: {name} rows must be sorted and distinct")
        names = list(splits)
        groups = {"train": self.train_groups, "val": self.val_groups, "test": self.test_groups}
        for i, a in enumerate(names):
            for b in names[i + 1 :]:
                rows = np.intersect1d(splits[a], splits[b])
                shared = sorted(set(groups[a]) & set(groups[b]))
                if rows.size or shared:
                    raise ValueError(
                        f"Fold {self.index}: {a} and {b} overlap in rows {rows[:5].tolist()} "
                        f"and groups {shared[:5]}; the splits must be disjoint"
                    )


def object_folds(objects: Sequence[str], categories: Sequence[str], k: int = 5) -> list[Fold]:
    """Object-based k-fold cross-validation of CY101 (see the module docstring for the fold rules).

    Args:
        objects: ``[N]`` object name of each recording (``ball_base``); objects repeat across executions.
        categories: ``[N]`` category of each recording (``ball``).
        k: the number of folds: the number of objects of a complete category.

    Returns:
        ``k`` folds; fold ``i`` tests the ``i``-th object (alphabetical) of every category and validates
        on its ``(i + 1) mod k``-th. A category with fewer than ``k`` objects (its only recordings skipped
        as bad input, say) fills the first slots: it is tested in fewer folds (see `short_categories`).

    Raises:
        ValueError: when the columns differ in length, ``k < 3``, an object is listed under two categories,
            or a category has more than ``k`` objects or fewer than 3 (one to test, one to validate, one to
            train on; the message names the category).
    """
    if len(objects) != len(categories):
        raise ValueError(f"objects has {len(objects)} rows but categories has {len(categories)}")
    if k < 3:
        raise ValueError(
            f"object_folds needs k >= 3 (one test, one validation and at least one training "
            f"object per category), got k={k}"
        )
    if not objects:
        raise ValueError("object_folds got no recordings")
    category_of: dict[str, str] = {}
    for obj, cat in zip(objects, categories, strict=True):
        if category_of.setdefault(obj, cat) != cat:
            raise ValueError(
                f"object {obj!r} is listed under two categories, {category_of[obj]!r} and {cat!r}"
            )
    members: dict[str, list[str]] = {}
    for obj, cat in sorted(category_of.items()):
        members.setdefault(cat, []).append(obj)
    for cat, objs in sorted(members.items()):
        if not 3 <= len(objs) <= k:
            raise ValueError(
                f"category {cat!r} has {len(objs)} objects {objs}, expected {k} (at least 3): object-based "
                f"{k}-fold cross-validation holds out one object of every category per fold"
            )
    ordered = [members[cat] for cat in sorted(members)]

    def slot(i: int) -> list[str]:
        return [objs[i % k] for objs in ordered if i % k < len(objs)]

    return [_fold(i, objects, slot(i), slot(i + 1)) for i in range(k)]


def short_categories(categories: Sequence[str], objects: Sequence[str], k: int) -> dict[str, int]:
    """Categories with fewer than ``k`` distinct objects, and how many they have: `object_folds` tests
    them in that many folds only."""
    members: dict[str, set[str]] = {}
    for obj, cat in zip(objects, categories, strict=True):
        members.setdefault(cat, set()).add(obj)
    return {cat: len(objs) for cat, objs in sorted(members.items()) if len(objs) < k}


def group_folds(groups: Sequence[str], k: int) -> list[Fold]:
    """Group k-fold cross-validation (by subject, ...) by the round-robin rule of the module docstring.

    Args:
        groups: ``[N]`` group name of each recording (a subject id); groups repeat across recordings.
        k: the number of folds, at least 3 and at most the number of distinct groups.

    Returns:
        ``k`` folds; fold ``i`` tests the groups at positions ``i, i + k, i + 2k, ...`` of the sorted groups.

    Raises:
        ValueError: when there are fewer than 3 distinct groups, ``k < 3`` or ``k`` exceeds the number
            of groups.
    """
    distinct = sorted(set(groups))
    if len(distinct) < 3:
        raise ValueError(
            f"group_folds needs at least 3 distinct groups (train, validation, test), "
            f"got {len(distinct)}: {distinct}"
        )
    if k < 3:
        raise ValueError(f"group_folds needs k >= 3 (train, validation, test), got k={k}")
    if k > len(distinct):
        raise ValueError(
            f"{k}-fold cross-validation by group needs at least {k} distinct groups, got {len(distinct)}: "
            f"{distinct}"
        )
    dealt = [distinct[j::k] for j in range(k)]
    return [_fold(i, groups, dealt[i], dealt[(i + 1) % k]) for i in range(k)]


def random_splits(
    recordings: Sequence[str], repeats: int, test_fraction: float, val_fraction: float, seed: int = 0
) -> list[Fold]:
    """Random train/validation/test splits of the recordings (the module docstring gives the rule).

    Args:
        recordings: ``[N]`` distinct recording ids.
        repeats: the number of splits.
        test_fraction: the fraction of the recordings tested in each split, in (0, 1).
        val_fraction: the fraction of the remaining recordings that validates, in (0, 1).
        seed: the base seed; split ``i`` uses ``numpy.random.default_rng((seed, i))``.

    Raises:
        ValueError: for repeated ids, fractions outside (0, 1), ``repeats < 1``, or so few recordings that a
            split would be empty.
    """
    ids = list(recordings)
    if len(set(ids)) != len(ids):
        raise ValueError("random_splits needs distinct recording ids")
    if repeats < 1:
        raise ValueError(f"random_splits needs repeats >= 1, got {repeats}")
    for name, value in (("test_fraction", test_fraction), ("val_fraction", val_fraction)):
        if not 0.0 < value < 1.0:
            raise ValueError(f"{name} must lie in (0, 1), got {value}")
    n_test = max(1, int(round(test_fraction * len(ids))))
    n_val = max(1, int(round(val_fraction * (len(ids) - n_test))))
    if len(ids) - n_test - n_val < 1:
        raise ValueError(
            f"{len(ids)} recordings are too few for test_fraction={test_fraction} and "
            f"val_fraction={val_fraction}: a split would have no training recording"
        )
    folds = []
    for i in range(repeats):
        order = np.random.default_rng((seed, i)).permutation(len(ids))
        test = [ids[j] for j in order[:n_test]]
        val = [ids[j] for j in order[n_test : n_test + n_val]]
        folds.append(_fold(i, ids, test, val))
    return folds


def without_validation(fold: Fold) -> Fold:
    """``fold`` with its validation rows and groups moved into training (nothing left to select on)."""
    return Fold(
        index=fold.index,
        train=np.union1d(fold.train, fold.val),
        val=np.zeros(0, dtype=fold.train.dtype),
        test=fold.test,
        train_groups=tuple(sorted({*fold.train_groups, *fold.val_groups})),
        val_groups=(),
        test_groups=fold.test_groups,
    )


def select_folds(folds: list[Fold], wanted: Sequence[int] | None) -> list[Fold]:
    """The folds named by ``cv.folds`` (all when None).

    Raises:
        ValueError: naming the folds that do not exist.
    """
    if wanted is None:
        return folds
    unknown = sorted(set(wanted) - set(range(len(folds))))
    if unknown:
        raise ConfigError(f"cv.folds={list(wanted)}: folds {unknown} do not exist (0..{len(folds) - 1})")
    return [folds[i] for i in wanted]


def _fold(index: int, groups: Sequence[str], test: Sequence[str], val: Sequence[str]) -> Fold:
    """The fold that tests the rows of the ``test`` groups, validates on ``val`` and trains on the rest."""
    test_set, val_set = set(test), set(val)
    is_test = np.array([g in test_set for g in groups], dtype=bool)
    is_val = np.array([g in val_set for g in groups], dtype=bool)
    is_train = ~(is_test | is_val)
    return Fold(
        index=index,
        train=np.flatnonzero(is_train),
        val=np.flatnonzero(is_val),
        test=np.flatnonzero(is_test),
        train_groups=tuple(sorted(set(groups) - test_set - val_set)),
        val_groups=tuple(sorted(val)),
        test_groups=tuple(sorted(test)),
    )


def split_per_class(
    labels: Sequence[Hashable],
    groups: Sequence[Hashable] | None = None,
    ratio: tuple[int, int] = (5, 1),
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Split clips into training and test with ``ratio`` (train : test) in every class, by whole groups.

    Within each class (in order of first appearance) the distinct groups are shuffled with
    ``np.random.default_rng(seed)`` and the first ``round(n_groups * test / (train + test))`` (half up) of
    them, at least one and at most ``n_groups - 1``, go to test; every clip follows its group.

    Args:
        labels: Class of each clip ``[N]`` (e.g. :func:`content_label` of each bottle).
        groups: Split unit of each clip ``[N]``, one class per group; the protocol passes
            :attr:`ClipTable.trials`. ``None``: each clip on its own.
        ratio: ``(train, test)`` positive integers.
        seed: Seed of the shuffles.

    Returns:
        ``(train, test)``: sorted int64 clip indices, disjoint, together ``0 .. N - 1``.

    Raises:
        ValueError: bad ``ratio``; ``groups`` not as long as ``labels`` or a group in several classes; a
            class with a single group.
    """
    if len(ratio) != 2 or any(isinstance(r, bool) or int(r) != r or r < 1 for r in ratio):
        raise ValueError(f"ratio: expected two positive integers (train, test), got {ratio!r}")
    labels = list(labels)
    groups = list(range(len(labels))) if groups is None else list(groups)
    if len(groups) != len(labels):
        raise ValueError(f"groups: expected {len(labels)} entries (one per label), got {len(groups)}")
    group_label: dict[Hashable, Hashable] = {}
    for group, label in zip(groups, labels, strict=True):
        if group_label.setdefault(group, label) != label:
            raise ValueError(
                f"groups: group {group!r} has clips of classes {group_label[group]!r}, {label!r}"
            )
    by_class: dict[Hashable, list[Hashable]] = {}
    for group, label in group_label.items():
        by_class.setdefault(label, []).append(group)
    rng = np.random.default_rng(seed)
    test_groups: set[Hashable] = set()
    for label, members in by_class.items():
        if len(members) < 2:
            raise ValueError(
                f"labels: class {label!r} has a single group {members[0]!r}; it cannot be split "
                "(every class needs at least 2 groups)"
            )
        n_test = int(np.floor(len(members) * ratio[1] / (ratio[0] + ratio[1]) + 0.5))
        n_test = min(max(n_test, 1), len(members) - 1)
        test_groups.update(members[i] for i in rng.permutation(len(members))[:n_test])
    is_test = np.array([g in test_groups for g in groups], dtype=bool)
    return np.flatnonzero(~is_test).astype(np.int64), np.flatnonzero(is_test).astype(np.int64)
