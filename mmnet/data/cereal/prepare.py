"""What a segmentation run needs of its data: generated when synthetic and absent, read, validated,
featurised (cached per recording) and folded by subject or at random."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig
from rich.progress import track

from mmnet.data.cereal.features import CerealFeatureCache, RecordingFeatures, label_counts, relabelled
from mmnet.data.cereal.htk_mfcc import HTKMFCCSettings
from mmnet.data.cereal.layout import CLASSES, GARBAGE, LABEL_SETS, find_recordings, validate
from mmnet.data.generation import generates
from mmnet.data.problems import Problem
from mmnet.data.splits import Fold, group_folds, random_splits, select_folds
from mmnet.errors import ConfigError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PreparedCereal:
    """The recordings' features (sorted by id), the folds over them (rows index ``recordings``), the
    recordings skipped for bad input, the class names in label order and the background class (garbage:
    what the segmental scores leave out)."""

    recordings: list[RecordingFeatures]
    folds: list[Fold]
    skipped: list[Problem]
    classes: tuple[str, ...] = CLASSES
    background: str = GARBAGE


def _ensure_synthetic(cfg: DictConfig) -> None:
    from mmnet.data.cereal.synth.generate import CerealSettings, generate

    gen = cfg.data.generate
    settings = CerealSettings(
        seed=gen.seed, subjects=gen.subjects, recordings_per_subject=gen.recordings_per_subject
    )
    generate(cfg.data.root, settings, workers=cfg.workers or None, progress=cfg.progress)


def folds_for(cfg: DictConfig, recordings: list[RecordingFeatures]) -> list[Fold]:
    """The folds ``cfg.cv`` asks for: subject-based (``group``) or the paper's random splits."""
    if cfg.cv.kind == "group":
        try:
            folds = group_folds([r.subject for r in recordings], cfg.cv.k)
        except ValueError as error:
            raise ValueError(
                f"subject folds: {error}; record or generate more subjects (data.generate.subjects), "
                "lower cv.k (3 at least), or split at random (cv=random10)"
            ) from None
    elif cfg.cv.kind == "random":
        folds = random_splits(
            [r.id for r in recordings], cfg.cv.repeats, cfg.cv.test_fraction, cfg.cv.val_fraction, cfg.cv.seed
        )
    else:
        raise ConfigError(f"cv.kind={cfg.cv.kind!r}: segmentation folds are 'group' (by subject) or 'random'")
    return select_folds(folds, cfg.cv.folds)


def prepare_cereal(cfg: DictConfig) -> PreparedCereal:
    """Generate (synthetic data), read, validate, featurise and fold the configured cereal dataset."""
    if cfg.data.layout != "cereal":
        raise ConfigError(f"task=segment reads the cereal layout, but data.layout={cfg.data.layout!r}")
    labels = cfg.data.get("labels", "all")
    if labels not in LABEL_SETS:
        raise ConfigError(f"data.labels={labels!r}: expected one of {sorted(LABEL_SETS)}")
    classes = LABEL_SETS[labels]
    if generates(cfg.data):
        _ensure_synthetic(cfg)
    root = Path(cfg.data.root)
    found = find_recordings(root)
    recordings, problems = validate(found, on_bad=cfg.data.on_bad)
    if not recordings:
        raise ValueError(f"{root}: no valid cereal recordings (expected <subject>/<recording>/audio.wav ...)")
    cache = CerealFeatureCache(cfg.cache_dir, root, cfg.data.features.channel, HTKMFCCSettings())
    features = [
        cache.load(r)
        for r in track(
            sorted(recordings, key=lambda r: r.id), description="cereal features", disable=not cfg.progress
        )
    ]
    if classes != CLASSES:
        features = [relabelled(f, classes) for f in features]
    log.info("%d recordings, frames per class: %s", len(features), label_counts(features, classes))
    return PreparedCereal(features, folds_for(cfg, features), list(problems), classes)


def summary(data: PreparedCereal) -> dict:
    """What ``data_summary.json`` records of a segmentation run's data."""
    return {
        "recordings": len(data.recordings),
        "subjects": sorted({r.subject for r in data.recordings}),
        "classes": list(data.classes),
        "frames_per_class": label_counts(data.recordings, data.classes),
        "duration_s": float(sum(r.times_s[-1] - r.times_s[0] for r in data.recordings)),
        "folds": [
            {
                "fold": f.index,
                "train": len(f.train),
                "val": len(f.val),
                "test": len(f.test),
                "test_groups": list(f.test_groups),
            }
            for f in data.folds
        ],
        "skipped": [p.as_dict() for p in data.skipped],
    }
