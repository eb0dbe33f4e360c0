"""The SVM baseline of paper 002's Table I (Sinapov et al. 2014, its ref. [10]), on one fold.

Per modality, a recording is described by hand-crafted features (`mmnet.data.cy101.handcrafted`) and
classified by one scikit-learn `SVC`; the modalities' class probabilities are combined, each weighted by
its SVM's accuracy on the training objects (the original's rule). On one fold:

1. vision: a codebook of ``words`` visual words, k-means (`MiniBatchKMeans`) on at most
   ``codebook_descriptors`` SIFT descriptors drawn from the training objects' frames only; every
   descriptor goes to its nearest word; a recording is its bag of words (square-rooted), then its flow
   histogram;
2. each modality's vectors are standardised with the mean and deviation of the rows an SVM is fitted on;
3. kernel and C: each (kernel, C) of ``model.kernels`` x ``model.C`` is fitted on the training objects
   and scored on the fold's validation objects; the most accurate wins (ties: the first in grid order).
   With no validation objects (``cv.validation=none``) each is scored by the cross-validation of step 4
   instead. The test objects play no part in any choice;
4. weight: the accuracy of that SVM on the training objects, measured without scoring rows it was fitted
   on: cross-validation within the training objects, leaving one training object of every category out
   at a time (as the outer folds do), pooled over the held-out rows;
5. the SVM with the chosen settings is fitted on all the training objects, its probabilities Platt-scaled
   (`CalibratedClassifierCV`, a sigmoid per class fitted on the decision values of the same held-out
   training objects); the combination ``p(c) = sum_m w_m p_m(c) / sum_m w_m`` classifies.

Test predictions are also made with the inputs truncated to 10%, 20%, ... of the interaction as the
network's are (`mmnet.tasks.categorize.task.truncate`): the last kept frame repeated (so no flow after
it), the audio and haptic streams after the cut set to their training mean.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from rich.progress import track
from sklearn.calibration import CalibratedClassifierCV
from sklearn.cluster import MiniBatchKMeans
from sklearn.exceptions import ConvergenceWarning
from sklearn.pipeline import Pipeline, make_pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC

from mmnet.data.cy101.featureset import FeatureSet
from mmnet.data.cy101.handcrafted import (
    HandcraftedFeatures,
    VisionParts,
    audio_vector,
    bag_of_words,
    flow_vector,
    haptic_vector,
)
from mmnet.data.cy101.streaming import kept_steps
from mmnet.data.splits import Fold

log = logging.getLogger(__name__)

SPLITS = ("train", "val", "test")


def settings_of(cfg: DictConfig) -> HandcraftedFeatures:
    return HandcraftedFeatures(**OmegaConf.to_container(cfg.model.features, resolve=True))


# --- features of a fold ----------------------------------------------------------------------------------


class Codebook:
    """Visual words: k-means centres of training descriptors; `counts` gives words per frame."""

    def __init__(self, kmeans: MiniBatchKMeans) -> None:
        self.kmeans = kmeans

    @property
    def words(self) -> int:
        return int(self.kmeans.n_clusters)

    @classmethod
    def fit(cls, parts: VisionParts, rows: np.ndarray, settings: HandcraftedFeatures, seed: int) -> Codebook:
        """k-means of at most ``settings.codebook_descriptors`` descriptors of ``rows`` (drawn with ``seed``).

        Raises:
            ValueError: when ``rows`` have fewer descriptors than ``settings.words``.
        """
        descriptors, _ = parts.row_descriptors(np.sort(rows))
        if len(descriptors) < settings.words:
            raise ValueError(
                f"{len(descriptors)} training descriptors for a codebook of {settings.words} words: "
                "lower model.features.words"
            )
        rng = np.random.default_rng(seed)
        if len(descriptors) > settings.codebook_descriptors:
            drawn = rng.choice(len(descriptors), settings.codebook_descriptors, replace=False)
            descriptors = descriptors[np.sort(drawn)]
        kmeans = MiniBatchKMeans(
            n_clusters=settings.words, batch_size=4096, n_init=3, max_iter=100, random_state=seed
        )
        kmeans.fit(descriptors.astype(np.float32))
        return cls(kmeans)

    def counts(self, parts: VisionParts, rows: np.ndarray, chunk_rows: int = 64) -> np.ndarray:
        """``[len(rows), T, words]`` int32: how many of each frame's descriptors fall to each word."""
        t = parts.counts.shape[1]
        out = np.zeros((len(rows), t, self.words), np.int32)
        for start in range(0, len(rows), chunk_rows):
            chunk = np.asarray(rows[start : start + chunk_rows])
            descriptors, counts = parts.row_descriptors(chunk)
            if len(descriptors) == 0:
                continue
            words = self.kmeans.predict(descriptors.astype(np.float32))
            frame = np.repeat(np.arange(counts.size), counts.ravel())  # row-major (row, frame) of each
            flat = np.bincount(frame * self.words + words, minlength=counts.size * self.words)
            out[start : start + len(chunk)] = flat.reshape(len(chunk), t, self.words)
        return out


def vision_vectors(
    word_counts: np.ndarray, flow: np.ndarray, settings: HandcraftedFeatures, fraction: float = 1.0
) -> np.ndarray:
    """``[N, words + flow]``: bag of words and flow vector of recordings with ``[N, T, K]`` word counts and
    ``[N, T - 1, B]`` flow histograms, seen up to ``fraction`` (the last kept frame repeated after it)."""
    t = word_counts.shape[1]
    keep = kept_steps(fraction, t)
    counts = word_counts[:, :keep].sum(axis=1) + (t - keep) * word_counts[:, keep - 1]
    flow = np.array(flow, np.float32)
    flow[:, max(keep - 1, 0) :] = 0.0  # pairs of a repeated frame do not move
    words = bag_of_words(counts[:, None], settings.hellinger)
    return np.concatenate([words, flow_vector(flow, settings)], axis=1)


def stream_vectors(
    features: FeatureSet,
    modality: str,
    rows: np.ndarray,
    settings: HandcraftedFeatures,
    fraction: float = 1.0,
    fill: np.ndarray | None = None,
) -> np.ndarray:
    """``[len(rows), D]`` audio (energy grid, from the log-mel channel) or haptic (torque bins) vectors, the
    streams seen up to ``fraction`` and ``fill`` ``[F or J]`` (their training mean) after it."""
    array = features.arrays[modality]
    if len(rows) == 0:  # no validation objects (cv.validation=none)
        size = settings.audio_freq_bins * settings.audio_time_bins
        return np.zeros((0, size if modality == "audio" else array.shape[1] * settings.haptic_time_bins))
    out = []
    for r in rows:
        x = np.array(array[r])
        x = x[0] if modality == "audio" else x  # [F, Ta] log-mel dB (the delta channel holds no energy)
        keep = kept_steps(fraction, x.shape[-1])
        if keep < x.shape[-1]:
            x[:, keep:] = fill[:, None]
        out.append(audio_vector(x, settings) if modality == "audio" else haptic_vector(x, settings))
    return np.stack(out)


def stream_means(features: FeatureSet, modality: str, rows: np.ndarray) -> np.ndarray:
    """``[F]`` mean log-mel per band (audio) or ``[J]`` mean torque per joint (haptic) over ``rows``."""
    array = features.arrays[modality]
    sums = sum(np.asarray(array[r][0] if modality == "audio" else array[r], np.float64).sum(-1) for r in rows)
    return sums / (len(rows) * array.shape[-1])


@dataclass
class FoldVectors:
    """One modality's vectors (``[N, D]``) of a fold's training, validation and test rows."""

    train: np.ndarray
    val: np.ndarray
    test: np.ndarray
    test_at: Callable[[float], np.ndarray]
    """fraction -> ``[N_test, D]``, the test rows seen up to that fraction of the interaction."""


def fold_vectors(
    features: FeatureSet,
    parts: VisionParts | None,
    fold: Fold,
    modality: str,
    settings: HandcraftedFeatures,
    seed: int,
) -> tuple[FoldVectors, dict]:
    """A modality's vectors of ``fold`` (the codebook fitted on its training rows), and what was fitted."""
    if modality == "vision":
        codebook = Codebook.fit(parts, fold.train, settings, seed)
        counts = {s: codebook.counts(parts, getattr(fold, s)) for s in SPLITS}
        flow = {s: parts.flow[getattr(fold, s)] for s in SPLITS}
        full = {s: vision_vectors(counts[s], flow[s], settings) for s in counts}
        return (
            FoldVectors(
                full["train"],
                full["val"],
                full["test"],
                lambda f: vision_vectors(counts["test"], flow["test"], settings, f),
            ),
            {"words": codebook.words},
        )
    fill = stream_means(features, modality, fold.train)
    full = {s: stream_vectors(features, modality, getattr(fold, s), settings) for s in SPLITS}
    return (
        FoldVectors(
            full["train"],
            full["val"],
            full["test"],
            lambda f: stream_vectors(features, modality, fold.test, settings, f, fill),
        ),
        {},
    )


# --- the SVMs ----------------------------------------------------------------------------------------------


def pipeline(kernel: str, c: float, gamma) -> Pipeline:
    """Standardisation (fitted on the rows it is fitted on) and an SVC."""
    return make_pipeline(StandardScaler(), SVC(kernel=kernel, C=c, gamma=gamma))


def _fit(model, x: np.ndarray, y: np.ndarray):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return model.fit(x, y)


def select(x_train, y_train, x_val, y_val, kernels, cs, gamma) -> tuple[tuple[str, float], dict]:
    """The (kernel, C) most accurate on the validation rows (ties: the first), and every score."""
    scores = {}
    for kernel in kernels:
        for c in cs:
            model = _fit(pipeline(kernel, float(c), gamma), x_train, y_train)
            scores[(kernel, float(c))] = float((model.predict(x_val) == y_val).mean())
    best = max(scores, key=scores.get)  # max keeps the first of equal scores
    return best, scores


def select_cross_validated(x, y, splits, kernels, cs, gamma) -> tuple[tuple[str, float], dict]:
    """The (kernel, C) with the best `cross_validated_accuracy` on the training rows (ties: the first):
    the choice where a fold has no validation objects (``cv.validation=none``)."""
    scores = {
        (kernel, float(c)): cross_validated_accuracy(x, y, splits, kernel, float(c), gamma)
        for kernel in kernels
        for c in cs
    }
    best = max(scores, key=lambda k: -1.0 if np.isnan(scores[k]) else scores[k])
    return best, scores


def object_splits(objects: list[str], categories: list[str]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Cross-validation within training rows by object: split ``j`` holds out the ``j``-th object
    (alphabetical) of every category and fits on the rest; splits whose fitting part lacks a class that the
    rows have are left out (a category with a single object)."""
    slot: dict[str, int] = {}
    for cat in sorted(set(categories)):
        for j, obj in enumerate(sorted({o for o, k in zip(objects, categories, strict=True) if k == cat})):
            slot[obj] = j
    slots = np.array([slot[o] for o in objects])
    classes = set(categories)
    splits = []
    for j in range(int(slots.max()) + 1):
        fit, held = np.flatnonzero(slots != j), np.flatnonzero(slots == j)
        if {categories[i] for i in fit} == classes:
            splits.append((fit, held))
    return splits


def cross_validated_accuracy(x: np.ndarray, y: np.ndarray, splits, kernel: str, c: float, gamma) -> float:
    """Accuracy pooled over the held-out rows of ``splits``, each fitted on its other rows (NaN: no split)."""
    right = total = 0
    for fit, held in splits:
        model = _fit(pipeline(kernel, c, gamma), x[fit], y[fit])
        right += int((model.predict(x[held]) == y[held]).sum())
        total += len(held)
    return right / total if total else float("nan")


def calibrated(kernel: str, c: float, gamma, splits) -> CalibratedClassifierCV:
    """The SVM with Platt-scaled probabilities (a sigmoid per class, one against the rest, normalised):
    the sigmoids fitted on the decision values of rows held out by ``splits`` (the training objects left out
    in turn; 3-fold stratified without two splits), the SVM itself then fitted on all rows."""
    cv = splits if len(splits) >= 2 else 3
    return CalibratedClassifierCV(pipeline(kernel, c, gamma), method="sigmoid", cv=cv, ensemble=False)


def _probabilities(model, x: np.ndarray, n_classes: int) -> np.ndarray:
    """``[N, n_classes]``: the model's probabilities, zero for classes it never saw."""
    out = np.zeros((len(x), n_classes))
    out[:, model.classes_] = model.predict_proba(x)
    return out


def combine(probs: dict[str, np.ndarray], weights: dict[str, float]) -> np.ndarray:
    """``sum_m w_m p_m / sum_m w_m`` (equal weights when none is positive)."""
    w = {m: max(float(weights[m]), 0.0) if np.isfinite(weights[m]) else 0.0 for m in probs}
    if sum(w.values()) <= 0:
        w = dict.fromkeys(probs, 1.0)
    total = sum(w.values())
    return sum(w[m] * probs[m] for m in probs) / total


@dataclass
class FoldResult:
    """What a fold of the SVM baseline gives the job: the test predictions (``predictions.pt`` format) and
    the fold's extra metrics (per-modality settings, weights and accuracies; validation accuracy)."""

    predictions: dict
    metrics: dict


def fit_and_predict(
    cfg: DictConfig,
    features: FeatureSet,
    parts: VisionParts | None,
    fold: Fold,
    modalities: list[str],
    fractions: list[float],
) -> FoldResult:
    """Fit the per-modality SVMs of ``fold``, choose their settings on its validation objects (by
    cross-validation within the training objects where it has none), weight them by their accuracy on the
    training objects, and predict its test objects (also over interaction time)."""
    settings = settings_of(cfg)
    seed = int(cfg.seed) + fold.index
    labels = features.labels
    n_classes = len(features.classes)
    y = {s: labels[getattr(fold, s)] for s in SPLITS}
    splits = object_splits(
        [features.objects[i] for i in fold.train], [features.categories[i] for i in fold.train]
    )
    gamma, grid = cfg.model.gamma, (list(cfg.model.kernels), list(cfg.model.C))
    validated = len(fold.val) > 0
    val_probs, test_probs, over_time, weights, details = {}, {}, {}, {}, {}
    for m in track(modalities, description=f"fold {fold.index}: SVMs", disable=not cfg.progress):
        vectors, fitted = fold_vectors(features, parts, fold, m, settings, seed)
        if validated:
            (kernel, c), scores = select(vectors.train, y["train"], vectors.val, y["val"], *grid, gamma)
            weights[m] = cross_validated_accuracy(vectors.train, y["train"], splits, kernel, c, gamma)
        else:
            (kernel, c), scores = select_cross_validated(vectors.train, y["train"], splits, *grid, gamma)
            weights[m] = scores[(kernel, c)]
        model = _fit(calibrated(kernel, c, gamma, splits), vectors.train, y["train"])
        if validated:
            val_probs[m] = _probabilities(model, vectors.val, n_classes)
        test_probs[m] = _probabilities(model, vectors.test, n_classes)
        steps = [_probabilities(model, vectors.test_at(f), n_classes) for f in fractions]
        over_time[m] = np.stack(steps, axis=1)
        details[m] = {
            "kernel": kernel,
            "C": c,
            "dims": int(vectors.train.shape[1]),
            "selected_on": "validation objects" if validated else "training objects, cross-validated",
            "selection_accuracy": scores[(kernel, c)],
            "grid": {f"{k} C={cc:g}": v for (k, cc), v in scores.items()},
            "weight": weights[m],
            "test_accuracy": float((test_probs[m].argmax(-1) == y["test"]).mean()),
            **fitted,
        }
        log.info(
            "fold %d %s: %s C=%g (%s %.3f), weight %.3f, test %.3f",
            fold.index,
            m,
            kernel,
            c,
            "validation" if validated else "cross-validated",
            details[m]["selection_accuracy"],
            weights[m],
            details[m]["test_accuracy"],
        )
    probs = combine(test_probs, weights)
    probs_over_time = combine(over_time, weights)
    timed = "vision" if "vision" in features.arrays else modalities[0]  # the network's clock: vision's
    duration_s = features.arrays[timed].shape[1 if timed == "vision" else -1] / features.rates_hz[timed]
    predictions = {
        "classes": features.classes,
        "objects": [features.objects[i] for i in fold.test],
        "executions": [int(features.executions[i]) for i in fold.test],
        "recording_ids": [features.recording_ids[i] for i in fold.test],
        "labels": torch.from_numpy(y["test"]),
        "probs": torch.from_numpy(probs).float(),
        "probs_over_time": torch.from_numpy(probs_over_time).float(),
        "time_s": torch.tensor(fractions) * duration_s,
        "modality_probs": {m: torch.from_numpy(p).float() for m, p in test_probs.items()},
        "weights": {m: float(w) for m, w in weights.items()},
    }
    metrics: dict = {f"accuracy_{m}": details[m]["test_accuracy"] for m in modalities}
    if validated:
        val_combined = combine(val_probs, weights)
        metrics["val"] = {
            "accuracy": float((val_combined.argmax(-1) == y["val"]).mean()),
            **{f"accuracy_{m}": float((val_probs[m].argmax(-1) == y["val"]).mean()) for m in modalities},
        }
    return FoldResult(predictions, metrics | {"svm": details})
