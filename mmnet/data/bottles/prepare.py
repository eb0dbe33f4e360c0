"""What a contents run needs of its data: generated when synthetic and absent, read, validated, and the
features of every clip (21 MFCC frames for the Bi-GRU, VGGish log-mel frames) computed once and cached.

Cache: ``<cache_root>/bottles/<hash of settings and dataset root>/features.npz`` holding both feature
streams concatenated over clips with their offsets, and a fingerprint of the clips (relative path, size,
modification time) that makes it stale when they change; written to a temporary name and renamed.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from omegaconf import DictConfig
from rich.progress import track

from mmnet.data.bottles.features import VGGISH_MELS, BottleMFCCSettings, bottle_mfcc, log_mel_patches
from mmnet.data.bottles.layout import BottleClip, find_clips, read_clip, validate
from mmnet.data.bottles.protocol import ClipTable
from mmnet.data.generation import generates
from mmnet.data.problems import Problem
from mmnet.errors import ConfigError
from mmnet.files import digest, fingerprint, save_npz

log = logging.getLogger(__name__)

BOTTLE_FEATURE_VERSION = 1


@dataclass(frozen=True)
class PreparedBottles:
    """The valid clips, their metadata table, and per clip ``mfcc`` ``[T_i, 21]`` and ``log_mel``
    ``[F_i, 64]`` (VGGish frames, whole 0.96 s patches only) float32 arrays; the clips skipped."""

    clips: list[BottleClip]
    table: ClipTable
    mfcc: list[np.ndarray]
    log_mel: list[np.ndarray]
    skipped: list[Problem]


def _ensure_synthetic(cfg: DictConfig) -> None:
    from mmnet.data.bottles.synth.generate import BottleSettings, generate

    settings = BottleSettings(seed=cfg.data.generate.seed, trials=cfg.data.generate.trials)
    generate(cfg.data.root, settings, workers=cfg.workers or None, progress=cfg.progress)


def _features(clips: list[BottleClip], settings: BottleMFCCSettings, progress: bool):
    mfcc, log_mel = [], []
    for clip in track(clips, description="bottle features", disable=not progress):
        samples, rate = read_clip(clip)
        mfcc.append(bottle_mfcc(samples, rate, settings))
        log_mel.append(log_mel_patches(samples, rate).reshape(-1, VGGISH_MELS))
    return mfcc, log_mel


def _split(arrays: np.ndarray, offsets: np.ndarray) -> list[np.ndarray]:
    return [arrays[a:b] for a, b in zip(offsets[:-1], offsets[1:], strict=True)]


def feature_cache_path(cache_dir: Path | str, root: Path, settings: BottleMFCCSettings) -> Path:
    """The cache file of a dataset's clip features: its name hashes every setting, the feature code's
    version and the dataset root."""
    made_with = {
        "version": BOTTLE_FEATURE_VERSION,
        "mfcc": asdict(settings),
        "root": str(Path(root).resolve()),
    }
    return Path(cache_dir) / "bottles" / digest(made_with)[:16] / "features.npz"


def prepare_bottles(cfg: DictConfig) -> PreparedBottles:
    """Generate (synthetic data), read, validate and featurise the configured bottle dataset."""
    if cfg.data.layout != "bottles":
        raise ConfigError(f"task=contents reads the bottles layout, but data.layout={cfg.data.layout!r}")
    if generates(cfg.data):
        _ensure_synthetic(cfg)
    root = Path(cfg.data.root)
    clips, problems = validate(find_clips(root), on_bad=cfg.data.on_bad)
    if not clips:
        raise ValueError(f"{root}: no valid bottle clips (expected a manifest.csv listing 6 s wav clips)")
    clips = sorted(clips, key=lambda c: c.id)
    settings = BottleMFCCSettings(noise_threshold_db=cfg.data.features.noise_threshold_db)
    path = feature_cache_path(cfg.cache_dir, root, settings)
    clips_fingerprint = fingerprint(root, [c.path for c in clips])
    cached = None
    if path.is_file():
        with np.load(path) as z:
            if str(z["fingerprint"]) == clips_fingerprint:
                cached = (_split(z["mfcc"], z["mfcc_offsets"]), _split(z["log_mel"], z["log_mel_offsets"]))
    if cached is None:
        mfcc, log_mel = _features(clips, settings, cfg.progress)
        path.parent.mkdir(parents=True, exist_ok=True)
        save_npz(
            path,
            fingerprint=np.array(clips_fingerprint),
            mfcc=np.concatenate(mfcc),
            mfcc_offsets=np.cumsum([0] + [len(m) for m in mfcc]),
            log_mel=np.concatenate(log_mel),
            log_mel_offsets=np.cumsum([0] + [len(m) for m in log_mel]),
        )
        cached = (mfcc, log_mel)
    return PreparedBottles(clips, ClipTable.from_clips(clips), cached[0], cached[1], list(problems))
