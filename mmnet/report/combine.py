"""One model's predictions combined across behaviors, as the dataset's authors did (Sinapov et al. 2014).

A robot that pressed, shook and tapped the same object can multiply what each behavior's model believes:
the combined class is ``argmax_c sum_b log p_b(c)`` over the behaviors ``b``. Examples are matched on
(fold, object, execution), so the same physical exploration is combined, and only test objects of the
same fold meet.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

LOG_FLOOR = 1e-12
"""Smallest probability used, so that one behavior's zero does not make every class impossible."""


@dataclass(frozen=True)
class Combined:
    """Accuracy of the combined behaviors.

    Attributes:
        behaviors: the behaviors combined, in the order given.
        folds: the folds present for every behavior.
        examples: ``[K]`` matched examples per fold.
        per_fold: ``[K]`` accuracy in [0, 1] per fold.
    """

    behaviors: tuple[str, ...]
    folds: tuple[int, ...]
    examples: np.ndarray
    per_fold: np.ndarray

    @property
    def mean(self) -> float:
        return float(self.per_fold.mean())

    @property
    def std(self) -> float:
        return float(self.per_fold.std(ddof=0))


def _keyed(predictions: Mapping, where: str) -> dict[tuple[str, int], int]:
    keys = [(str(o), int(e)) for o, e in zip(predictions["objects"], predictions["executions"], strict=True)]
    if len(set(keys)) != len(keys):
        raise ValueError(f"{where}: the same (object, execution) appears twice")
    return {k: i for i, k in enumerate(keys)}


def align(parts: Mapping[str, Mapping], where: str) -> tuple[list[tuple[str, int]], np.ndarray, np.ndarray]:
    """The examples that every behavior's predictions hold, matched on (object, execution).

    Args:
        parts: behavior -> one fold's ``predictions.pt`` dict (``objects``, ``executions``, ``labels``,
            ``probs`` ``[N, C]``, ``classes``).
        where: the fold, for messages.

    Returns:
        the common ``(object, execution)`` keys, sorted (empty when there are none); their probabilities
        ``[N, B, C]`` float64, behaviors in ``parts``' order; their labels ``[N]``.

    Raises:
        ValueError: for behaviors with different classes, an example labelled differently, or an
            example that appears twice.
    """
    behaviors = list(parts)
    classes = [list(p["classes"]) for p in parts.values()]
    if any(c != classes[0] for c in classes):
        raise ValueError(f"{where}: behaviors {behaviors} have different classes {classes}")
    keyed = [_keyed(p, f"{b} {where}") for b, p in parts.items()]
    common = sorted(set.intersection(*(set(k) for k in keyed)))
    rows = [[k[key] for key in common] for k in keyed]
    probs = np.stack(
        [np.asarray(p["probs"], dtype=np.float64)[r] for p, r in zip(parts.values(), rows, strict=True)],
        axis=1,
    )
    labels = [np.asarray(p["labels"])[r] for p, r in zip(parts.values(), rows, strict=True)]
    for b, these in zip(behaviors, labels, strict=True):
        if not np.array_equal(these, labels[0]):
            bad = common[int(np.flatnonzero(these != labels[0])[0])]
            raise ValueError(f"{where}: {b} labels {bad} differently from {behaviors[0]}")
    return common, probs, labels[0].astype(np.int64)


def combine_behaviors(predictions: Mapping[str, Mapping[int, Mapping]]) -> Combined:
    """Combine ``predictions[behavior][fold]`` (each a ``predictions.pt`` dict) by summed log probability.

    Args:
        predictions: behavior -> fold -> ``objects`` ``[N]``, ``executions`` ``[N]``, ``labels`` ``[N]``,
            ``probs`` ``[N, C]`` and ``classes``; at least two behaviors.

    Returns:
        per-fold accuracy over the examples that every behavior has.

    Raises:
        ValueError: for fewer than two behaviors, behaviors with different classes, one object with two
            labels, or no example in common.
    """
    behaviors = tuple(predictions)
    if len(behaviors) < 2:
        raise ValueError(f"combining needs at least two behaviors, got {list(behaviors)}")
    folds = sorted(set.intersection(*(set(predictions[b]) for b in behaviors)))
    kept, accuracy, examples = [], [], []
    for fold in folds:
        common, probs, labels = align({b: predictions[b][fold] for b in behaviors}, f"fold {fold}")
        if not common:
            continue
        log_p = np.log(np.maximum(probs, LOG_FLOOR)).sum(axis=1)
        accuracy.append(float((log_p.argmax(axis=1) == labels).mean()))
        examples.append(len(common))
        kept.append(fold)
    if not examples:
        raise ValueError(f"behaviors {list(behaviors)} share no (fold, object, execution)")
    return Combined(behaviors, tuple(kept), np.array(examples), np.array(accuracy))
