"""What a run needs of its data: generated when synthetic and absent, indexed, validated, cached, folded."""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from mmnet.data.cy101.behaviors import Behavior, behavior
from mmnet.data.cy101.cache import FeatureCache
from mmnet.data.cy101.features import ExplorationFeatures
from mmnet.data.cy101.featureset import FeatureSet
from mmnet.data.cy101.layout import Index, read_cy101
from mmnet.data.cy101.synth.generate import ExploreSettings, generate, generated_behaviors
from mmnet.data.generation import generates
from mmnet.data.splits import (
    Fold,
    group_folds,
    object_folds,
    select_folds,
    short_categories,
    without_validation,
)
from mmnet.errors import ConfigError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PreparedData:
    behavior: Behavior
    index: Index
    features: FeatureSet
    folds: list[Fold]


def _behavior(cfg: DictConfig) -> Behavior:
    b = behavior(cfg.behavior.name)
    if b.folder != cfg.behavior.folder:
        raise ConfigError(
            f"behavior.folder={cfg.behavior.folder!r} does not match behavior {b.name!r}, "
            f"whose CY101 folder is {b.folder!r}"
        )
    return b


def _ensure_synthetic(cfg: DictConfig, b: Behavior) -> None:
    gen = cfg.data.generate
    settings = ExploreSettings(
        seed=gen.seed,
        objects_per_category=gen.objects_per_category,
        trials=gen.trials,
        categories=tuple(sorted(gen.categories)) if gen.categories else ExploreSettings().categories,
    )
    if b.name not in generated_behaviors(Path(cfg.data.root), settings):
        log.info("generating synthetic %s data under %s", b.name, cfg.data.root)
        timings = generate(cfg.data.root, settings, [b], workers=cfg.workers or None, progress=cfg.progress)
        for name, seconds in timings.items():
            log.info("generated %s in %.1f s", name, seconds)


def load_features(cfg: DictConfig) -> tuple[Behavior, Index, FeatureSet]:
    """Generate (synthetic data, when absent), index, validate and cache the configured behavior.

    Returns:
        the behavior, the index of its recordings, and their features (``features.meta["skipped"]`` lists
        the recordings left out as bad input).
    """
    if cfg.data.layout != "cy101":
        raise ConfigError(f"data.layout={cfg.data.layout!r}: only 'cy101' exists so far")
    b = _behavior(cfg)
    if generates(cfg.data):
        _ensure_synthetic(cfg, b)
    # the reader's invalid files are raised by the cache with those its full read finds: one error for all
    index = read_cy101(cfg.data.root, [b], on_bad=cfg.data.on_bad, defer_invalid=True)
    settings = ExplorationFeatures(**OmegaConf.to_container(cfg.data.features))
    cache = FeatureCache(cfg.cache_dir, workers=cfg.workers or None, progress=cfg.progress)
    return b, index, cache.load(cfg.data.name, b, settings, index, on_bad=cfg.data.on_bad)


VALIDATIONS = ("objects", "none")
"""``cv.validation``: select on a validation object per category, or train on all non-test objects for
a fixed number of epochs and keep the last checkpoint (the paper's setting)."""


def fold_features(cfg: DictConfig, features: FeatureSet) -> list[Fold]:
    """The folds ``cfg.cv`` asks for over the recordings of ``features``: object-based or by group."""
    if cfg.cv.kind == "object":
        folds = object_folds(features.objects, features.categories, cfg.cv.k)
    elif cfg.cv.kind == "group":
        folds = group_folds(features.objects, cfg.cv.k)
    else:
        raise ConfigError(f"cv.kind={cfg.cv.kind!r}: expected 'object' or 'group'")
    validation = cfg.cv.get("validation", "objects")
    if validation not in VALIDATIONS:
        raise ConfigError(f"cv.validation={validation!r}: expected one of {VALIDATIONS}")
    if validation == "none":
        folds = [without_validation(f) for f in folds]
    return select_folds(folds, cfg.cv.folds)


def prepare_data(cfg: DictConfig) -> PreparedData:
    """Generate (synthetic data, when absent), index, validate, cache and fold the configured behavior."""
    b, index, features = load_features(cfg)
    return PreparedData(b, index, features, fold_features(cfg, features))


def summary(data: PreparedData, k: int | None = None) -> dict:
    """What ``data_summary.json`` records of a categorization run's data; ``short_categories`` lists the
    categories with fewer than ``k`` objects (object-based folds test them in fewer folds)."""
    f = data.features
    return {
        "behavior": data.behavior.name,
        "folder": data.behavior.folder,
        "recordings": len(f),
        "objects": len(set(f.objects)),
        "categories": len(f.classes),
        "classes": f.classes,
        "shapes": {m: list(a.shape[1:]) for m, a in f.arrays.items()},
        "rates_hz": f.rates_hz,
        "cache": f.meta.get("path"),
        "folds": [
            {
                "fold": fold.index,
                "train": len(fold.train),
                "val": len(fold.val),
                "test": len(fold.test),
                "test_objects": list(fold.test_groups),
            }
            for fold in data.folds
        ],
        "short_categories": short_categories(f.categories, f.objects, k) if k else {},
        "audio_rates_hz": dict(
            sorted(Counter(r.audio_rate_hz for r in data.index.recordings if r.audio_rate_hz).items())
        ),
        "skipped": f.meta.get("skipped", []),
    }
