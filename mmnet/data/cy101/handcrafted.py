"""Hand-crafted features of exploration recordings for the SVM baseline of paper 002's Table I.

Tatiya & Sinapov (ICRA 2019) compare their network with the SVM of Sinapov et al. (their ref. [10]),
which describes a recording by hand-crafted features per modality: a bag of visual words of SURF
descriptors and a histogram of optical flow, a coarse grid of the sound's spectrogram, and each joint's
torque in a few time bins. mmnet computes them from the same preprocessed tensors the network reads
(`mmnet.data.cy101.features`: ``vision`` uint8 ``[T, 3, 90, 120]`` at 10 fps, ``audio`` float32
``[2, 60, 5T]`` log-mel dB + delta, ``haptic`` float32 ``[7, 5T]`` torques at 50 Hz):

- vision, appearance: SIFT descriptors (OpenCV's main package; SURF is patented and only in the
  contrib build) of each grey frame, at most ``sift_keypoints`` per frame, the strongest; a recording is
  the histogram of their visual words, L1-normalised over all its frames, then square-rooted
  (``hellinger``; `bag_of_words`; the codebook is k-means on the training objects' descriptors, fitted
  per fold by the task);
- vision, motion: dense Farneback optical flow between consecutive frames; per frame pair, the flow
  magnitude summed into ``flow_orientations`` direction bins and divided by the pixel count
  (`flow_histograms`); a recording is the mean of its pairs' histograms in each of ``flow_time_bins``
  equal time bins (fewer where it has fewer pairs: ``look``'s 2 frames give 1);
- audio: the log-mel channel back to power, summed into ``audio_freq_bins`` mel x ``audio_time_bins``
  time cells (`energy_grid`), in dB;
- haptic: each joint's torque averaged in ``haptic_time_bins`` equal time bins (`time_bins`).

The per-frame vision parts (descriptors, flow histograms) do not depend on the fold and are slow to
compute, so `HandcraftedCache` keeps them beside the network's feature cache entry; the rest is cheap and
computed when needed.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from mmnet.data.cy101.featureset import FeatureSet
from mmnet.files import digest

log = logging.getLogger(__name__)

HANDCRAFTED_VERSION = 1
"""Bump when a change of this module changes the cached vision parts: the cache key includes it."""

DESCRIPTOR_SIZE = 128
"""SIFT: 4 x 4 cells x 8 orientations, integer values in [0, 255] (stored as uint8)."""

EPS_POWER = 1e-10
"""Power floor before the log of an audio cell (librosa's ``power_to_db`` amin)."""


CACHED_SETTINGS = (
    "sift_keypoints",
    "flow_orientations",
    "flow_pyr_scale",
    "flow_levels",
    "flow_winsize",
    "flow_iterations",
)
"""The `HandcraftedFeatures` fields that the cached per-frame vision parts depend on."""


@dataclass
class HandcraftedFeatures:
    """Settings of the hand-crafted features (`mmnet.data.cy101.handcrafted`).

    `CACHED_SETTINGS` define the cached per-frame parts (`vision_key`); the others pool them, or the
    audio and haptic tensors, per recording. ``words`` is the visual vocabulary's size; its k-means sees
    at most ``codebook_descriptors`` training descriptors, drawn at random. Not frozen, so that Hydra can
    override its fields (``model.features.words=100``).
    """

    sift_keypoints: int = 50
    flow_orientations: int = 8
    flow_pyr_scale: float = 0.5
    flow_levels: int = 3
    flow_winsize: int = 9
    flow_iterations: int = 3
    flow_time_bins: int = 10
    words: int = 200
    hellinger: bool = True
    codebook_descriptors: int = 100_000
    audio_time_bins: int = 10
    audio_freq_bins: int = 10
    haptic_time_bins: int = 10

    def vision_key(self) -> dict:
        """The settings that the cached vision parts depend on."""
        return {k: v for k, v in asdict(self).items() if k in CACHED_SETTINGS}

    def sizes(self, n_frames: int, n_joints: int = 7) -> dict[str, int]:
        """Length of each modality's feature vector for ``n_frames`` frames (vision: words, then flow)."""
        return {
            "vision": self.words + self.flow_orientations * min(self.flow_time_bins, n_frames - 1),
            "audio": self.audio_freq_bins * self.audio_time_bins,
            "haptic": n_joints * self.haptic_time_bins,
        }


# --- definitions ---------------------------------------------------------------------------------------


def grey(frames: np.ndarray) -> list[np.ndarray]:
    """``[T, 3, H, W]`` uint8 RGB -> T ``[H, W]`` uint8 grey images."""
    return [cv2.cvtColor(np.ascontiguousarray(f.transpose(1, 2, 0)), cv2.COLOR_RGB2GRAY) for f in frames]


def sift_descriptors(frames: np.ndarray, max_keypoints: int) -> list[np.ndarray]:
    """Per frame of ``[T, 3, H, W]`` uint8 RGB, the ``[n_t, 128]`` uint8 SIFT descriptors of at most
    ``max_keypoints`` keypoints (OpenCV keeps the strongest by response)."""
    sift = cv2.SIFT_create(nfeatures=max_keypoints)
    out = []
    for image in grey(frames):
        _, d = sift.detectAndCompute(image, None)
        d = np.zeros((0, DESCRIPTOR_SIZE), np.float32) if d is None else d[:max_keypoints]
        out.append(np.clip(np.rint(d), 0, 255).astype(np.uint8))
    return out


def flow_histograms(frames: np.ndarray, settings: HandcraftedFeatures) -> np.ndarray:
    """``[T - 1, B]`` float32: per consecutive frame pair, the Farneback flow's magnitude (pixels per frame)
    summed over the pixels whose flow points into each of B equal direction bins of [0, 2 pi), divided by
    the number of pixels (a static video gives zeros)."""
    images = grey(frames)
    b = settings.flow_orientations
    out = np.zeros((max(len(images) - 1, 0), b), np.float32)
    for t, (a, c) in enumerate(zip(images[:-1], images[1:], strict=True)):
        flow = cv2.calcOpticalFlowFarneback(
            a,
            c,
            None,
            settings.flow_pyr_scale,
            settings.flow_levels,
            settings.flow_winsize,
            settings.flow_iterations,
            5,
            1.1,
            0,
        )
        magnitude, angle = cv2.cartToPolar(flow[..., 0], flow[..., 1])
        bins = np.minimum((angle * (b / (2 * np.pi))).astype(np.int64), b - 1)
        out[t] = np.bincount(bins.ravel(), weights=magnitude.ravel(), minlength=b) / magnitude.size
    return out


def bin_edges(n: int, bins: int) -> np.ndarray:
    """``[bins + 1]`` edges of ``bins`` near-equal, non-empty runs of ``n`` steps (``n >= bins``)."""
    if n < bins or bins < 1:
        raise ValueError(f"cannot pool {n} steps into {bins} bins")
    return (np.arange(bins + 1, dtype=np.int64) * n) // bins


def energy_grid(log_mel_db: np.ndarray, freq_bins: int, time_bins: int) -> np.ndarray:
    """``[freq_bins, time_bins]`` float64: the power of a ``[F, T]`` log-mel spectrogram in dB, summed in
    equal runs of mel bands x frames (the grid's total is the spectrogram's total power)."""
    power = np.power(10.0, np.asarray(log_mel_db, np.float64) / 10.0)
    f_edges, t_edges = bin_edges(power.shape[0], freq_bins), bin_edges(power.shape[1], time_bins)
    return np.add.reduceat(np.add.reduceat(power, f_edges[:-1], axis=0), t_edges[:-1], axis=1)


def audio_vector(log_mel_db: np.ndarray, settings: HandcraftedFeatures) -> np.ndarray:
    """``[audio_freq_bins * audio_time_bins]`` float32: `energy_grid` in dB, frequency-major."""
    grid = energy_grid(log_mel_db, settings.audio_freq_bins, settings.audio_time_bins)
    return (10.0 * np.log10(np.maximum(grid, EPS_POWER))).astype(np.float32).ravel()


def time_bins(x: np.ndarray, bins: int) -> np.ndarray:
    """``[..., bins]``: the mean of ``x`` ``[..., T]`` over ``bins`` equal runs of its last axis."""
    edges = bin_edges(x.shape[-1], bins)
    sums = np.add.reduceat(np.asarray(x, np.float64), edges[:-1], axis=-1)
    return sums / np.diff(edges)


def haptic_vector(torques: np.ndarray, settings: HandcraftedFeatures) -> np.ndarray:
    """``[J * haptic_time_bins]`` float32: `time_bins` of each joint's torque, joint-major."""
    return time_bins(torques, settings.haptic_time_bins).astype(np.float32).ravel()


def bag_of_words(word_counts: np.ndarray, hellinger: bool = False) -> np.ndarray:
    """``[..., K]`` float32: per-frame visual word counts ``[..., T, K]`` summed over frames, L1-normalised
    (a recording without any keypoint gives zeros), square-rooted when ``hellinger`` (so that a linear
    kernel on them is the Bhattacharyya coefficient of the histograms)."""
    total = np.asarray(word_counts, np.float64).sum(axis=-2)
    histogram = total / np.maximum(total.sum(axis=-1, keepdims=True), 1.0)
    return (np.sqrt(histogram) if hellinger else histogram).astype(np.float32)


def flow_vector(pair_histograms: np.ndarray, settings: HandcraftedFeatures) -> np.ndarray:
    """``[..., bins * B]`` float32: per-pair flow histograms ``[..., T - 1, B]`` averaged in ``bins`` =
    min(``flow_time_bins``, T - 1) equal time bins, time-major (zeros without a pair)."""
    h = np.moveaxis(np.asarray(pair_histograms, np.float32), -2, -1)  # [..., B, T - 1]
    if h.shape[-1] == 0:
        return np.zeros(h.shape[:-1], np.float32)
    bins = min(settings.flow_time_bins, h.shape[-1])
    pooled = np.moveaxis(time_bins(h, bins), -1, -2)  # [..., bins, B]
    return pooled.reshape(*pooled.shape[:-2], bins * h.shape[-2]).astype(np.float32)


# --- the cache of the per-frame vision parts ------------------------------------------------------------


@dataclass(frozen=True)
class VisionParts:
    """Per-frame vision parts of N recordings, row-aligned with their `FeatureSet`.

    Attributes:
        descriptors: ``[M, 128]`` uint8 SIFT descriptors of every frame of every recording, in row then
            frame order (memory-mapped when read from the cache).
        counts: ``[N, T]`` int64 descriptors per frame.
        flow: ``[N, T - 1, B]`` float32 flow histogram of each consecutive frame pair.
        meta: how they were made.
    """

    descriptors: np.ndarray
    counts: np.ndarray
    flow: np.ndarray
    meta: dict

    @property
    def offsets(self) -> np.ndarray:
        """``[N, T + 1]`` int64: frame ``t`` of row ``n`` holds the descriptors
        ``offsets[n, t]:offsets[n, t + 1]``."""
        ends = np.cumsum(self.counts.ravel()).reshape(self.counts.shape)
        starts = ends - self.counts
        return np.concatenate([starts, ends[:, -1:]], axis=1)

    def row_descriptors(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The descriptors of ``rows`` (concatenated) and ``[len(rows), T]`` their counts per frame."""
        offsets = self.offsets
        pieces = [np.asarray(self.descriptors[offsets[r, 0] : offsets[r, -1]]) for r in rows]
        stacked = np.concatenate(pieces) if pieces else np.zeros((0, DESCRIPTOR_SIZE), np.uint8)
        return stacked, self.counts[rows]


def vision_parts(frames: np.ndarray, settings: HandcraftedFeatures) -> tuple[list[np.ndarray], np.ndarray]:
    """The per-frame parts of one recording: its descriptors per frame and its flow histograms."""
    return sift_descriptors(frames, settings.sift_keypoints), flow_histograms(frames, settings)


_WORKER_FRAMES: np.ndarray | None = None  # the vision memmap, inherited by forked workers


def _one(args) -> tuple[int, list[np.ndarray], np.ndarray]:
    i, settings = args
    descriptors, flow = vision_parts(np.asarray(_WORKER_FRAMES[i]), settings)
    return i, descriptors, flow


class HandcraftedCache:
    """Builds and opens the per-frame vision parts of a `FeatureSet` read from the feature cache.

    An entry lives beside the network's entry, ``<entry>/../handcrafted/<key>/`` (``descriptors.npy``,
    ``counts.npy``, ``flow.npy``, ``meta.json``), keyed by the network entry's name (its settings), the
    vision settings and `HANDCRAFTED_VERSION`; its ``meta.json`` holds the network entry's data
    fingerprint and recording ids, so an entry whose source was rebuilt on changed data is rebuilt too.
    It is built in a temporary folder and renamed into place, so a killed build leaves no partial entry.
    """

    def __init__(self, workers: int | None = None, progress: bool = True) -> None:
        self.workers = workers or min(multiprocessing.cpu_count(), 8)
        self.progress = progress

    @staticmethod
    def entry(features: FeatureSet, settings: HandcraftedFeatures) -> Path:
        source = features.meta.get("path")
        if source is None:
            raise ValueError("the hand-crafted cache needs features opened from the feature cache")
        key = digest({"version": HANDCRAFTED_VERSION, "source": Path(source).name, **settings.vision_key()})
        return Path(source).parent / "handcrafted" / key[:16]

    def load(self, features: FeatureSet, settings: HandcraftedFeatures) -> VisionParts:
        """The vision parts of ``features``, built first when absent or stale."""
        if "vision" not in features.arrays:
            raise ValueError("these features have no vision stream")
        path = self.entry(features, settings)
        meta_path = path / "meta.json"
        meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        if (
            meta.get("fingerprint") == features.meta.get("fingerprint")
            and meta.get("recording_ids") == features.recording_ids
        ):
            log.info("hand-crafted cache hit: %s", path)
        else:
            if meta:
                log.info("hand-crafted cache stale (its features changed): rebuilding %s", path)
            self._build(path, features, settings)
        return open_parts(path)

    def _build(self, path: Path, features: FeatureSet, settings: HandcraftedFeatures) -> None:
        global _WORKER_FRAMES
        from rich.progress import Progress

        started = time.perf_counter()
        frames = features.arrays["vision"]
        n, t = frames.shape[:2]
        descriptors: list[list[np.ndarray] | None] = [None] * n
        flow = np.zeros((n, max(t - 1, 0), settings.flow_orientations), np.float32)
        jobs = [(i, settings) for i in range(n)]
        _WORKER_FRAMES = frames
        try:
            with Progress(disable=not self.progress) as bar:
                task = bar.add_task("SIFT and optical flow", total=n)
                if self.workers > 1:
                    pool = multiprocessing.get_context("fork").Pool(self.workers)
                    results = pool.imap_unordered(_one, jobs, chunksize=2)
                else:
                    pool, results = None, map(_one, jobs)
                try:
                    for i, d, f in results:
                        descriptors[i], flow[i] = d, f
                        bar.advance(task)
                finally:
                    if pool is not None:
                        pool.terminate()
        finally:
            _WORKER_FRAMES = None
        counts = np.array([[len(d) for d in row] for row in descriptors], np.int64).reshape(n, t)
        flat = [d for row in descriptors for d in row]
        stacked = np.concatenate(flat) if flat else np.zeros((0, DESCRIPTOR_SIZE), np.uint8)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
        try:
            np.save(tmp / "descriptors.npy", stacked)
            np.save(tmp / "counts.npy", counts)
            np.save(tmp / "flow.npy", flow)
            meta = {
                "version": HANDCRAFTED_VERSION,
                "settings": settings.vision_key(),
                "source": features.meta.get("path"),
                "fingerprint": features.meta.get("fingerprint"),
                "recording_ids": list(features.recording_ids),
                "descriptors": int(stacked.shape[0]),
                "build_seconds": round(time.perf_counter() - started, 2),
            }
            (tmp / "meta.json").write_text(json.dumps(meta))
            old = path.with_name(f".{path.name}.old-{os.getpid()}") if path.exists() else None
            if old is not None:
                path.rename(old)
            tmp.rename(path)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        log.info(
            "built %s (%d recordings, %d descriptors) in %.1f s", path, n, len(stacked), meta["build_seconds"]
        )


def open_parts(path: Path | str) -> VisionParts:
    """Open a built hand-crafted entry (descriptors memory-mapped)."""
    path = Path(path)
    return VisionParts(
        descriptors=np.load(path / "descriptors.npy", mmap_mode="r"),
        counts=np.load(path / "counts.npy"),
        flow=np.load(path / "flow.npy"),
        meta=json.loads((path / "meta.json").read_text()),
    )
