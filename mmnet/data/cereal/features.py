"""The cereal paper's features of one recording, on one time axis, cached per recording.

Per recording (Pieropan et al., IROS 2014, section VI): HTK-style MFCC of one audio channel at 120 Hz
(39 dims: 13 cepstra with c0, deltas, delta-deltas), the pose-pair features (d, theta, d_theta) of every
object pair with the 30 Hz poses linearly interpolated to the MFCC frame times, and the label of every
frame. Times are on the recording clock: each MFCC frame's centre is mapped through the audio block
timestamps, so the audio clock's offset from the pose clock is undone, and only the frames inside the
interval both streams cover are kept (the paper's synchronisation).

The cache holds all 39 MFCC dims and all three pose features, so every feature subset a[1..n] and pose
combination of the paper reads the same entry; selection happens when a run builds its views
(`mmnet.data.cereal.views`). Layout: ``<cache_root>/cereal/<settings hash>/<subject>__<recording>.npz``,
each file written to a temporary name and renamed, with a fingerprint of its input files (relative path,
size, modification time) that makes it stale when they change.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from mmnet.data.cereal.htk_mfcc import HTKMFCCSettings, frame_times, htk_mfcc
from mmnet.data.cereal.layout import (
    CLASSES,
    GARBAGE,
    CerealRecording,
    frame_labels,
    read_audio,
    read_audio_times,
    read_labels,
    read_poses,
)
from mmnet.data.cereal.pose_features import common_interval, pose_pair_matrix
from mmnet.files import digest, fingerprint, save_npz

log = logging.getLogger(__name__)

CEREAL_FEATURE_VERSION = 1
POSE_FEATURES = ("d", "theta", "d_theta")


@dataclass(frozen=True)
class RecordingFeatures:
    """The features of one recording, one row per kept MFCC frame.

    Attributes:
        id: the recording's id (``s01/r03``).
        subject: the subject who performed it.
        times_s: ``[T]`` frame centre times on the recording clock (s), 120 Hz.
        audio: ``[T, 39]`` float32 HTK MFCC (13 static, 13 delta, 13 delta-delta).
        pose: ``[T, P, 3]`` float32 pose-pair features (d in metres, theta and d_theta in radians) of the
            ``P`` object pairs.
        pairs: ``P`` (object, object) name pairs, sorted.
        labels: ``[T]`` int64 class index (`CLASSES`) of each frame.
    """

    id: str
    subject: str
    times_s: np.ndarray
    audio: np.ndarray
    pose: np.ndarray
    pairs: tuple[tuple[str, str], ...]
    labels: np.ndarray

    @property
    def pair_roles(self) -> tuple[tuple[str, str], ...]:
        """The object-role pair (``("cup", "milk")``) of each object pair; the role is the name's prefix."""
        return tuple(tuple(sorted(name.split("_")[0] for name in pair)) for pair in self.pairs)

    def __len__(self) -> int:
        return len(self.times_s)


def extract_recording(
    recording: CerealRecording, channel: int, settings: HTKMFCCSettings
) -> RecordingFeatures:
    """Compute the features of one recording (see the module docstring).

    Raises:
        ValueError: naming the recording, when its audio and pose streams share no time interval.
    """
    samples, sample_rate = read_audio(recording, channel)
    if sample_rate != settings.sample_rate:
        raise ValueError(
            f"{recording.id}: audio at {sample_rate} Hz, expected {settings.sample_rate} Hz for the HTK MFCC"
        )
    sample_times = read_audio_times(recording)
    mfcc = htk_mfcc(samples, settings)
    centres = frame_times(len(mfcc), settings) * sample_rate
    times = np.interp(centres, np.arange(len(sample_times)), sample_times)
    # pose_features takes scipy's (x, y, z, w) quaternions; the layout stores (w, x, y, z)
    poses = {
        name: (track.times_s, track.position_m, track.quaternion[:, [1, 2, 3, 0]])
        for name, track in read_poses(recording).items()
    }
    start, end = common_interval(times, [t for t, _, _ in poses.values()])
    keep = (times >= start) & (times <= end)
    if not keep.any():
        raise ValueError(
            f"{recording.id}: the audio ({times[0]:.2f}-{times[-1]:.2f} s) and the poses share no interval"
        )
    times, mfcc = times[keep], mfcc[keep]
    pairs, pose = pose_pair_matrix(poses, times, "d+theta+d_theta")
    video_start_s = recording.video_span_s[0] if recording.video_span_s else None
    labels = frame_labels(read_labels(recording.labels, video_start_s), times)
    return RecordingFeatures(
        id=recording.id,
        subject=recording.subject,
        times_s=times,
        audio=mfcc.astype(np.float32),
        pose=pose.astype(np.float32),
        pairs=tuple(tuple(p) for p in pairs),
        labels=np.asarray(labels, dtype=np.int64),
    )


class CerealFeatureCache:
    """Per-recording feature files under ``<root>/cereal/<settings hash>/``."""

    def __init__(self, root: Path | str, dataset_root: Path | str, channel: int, settings: HTKMFCCSettings):
        self.dataset_root = Path(dataset_root).resolve()
        key = digest(
            {
                "version": CEREAL_FEATURE_VERSION,
                "mfcc": settings.__dict__,
                "channel": channel,
                "dataset": str(self.dataset_root),
            }
        )[:16]
        self.folder = Path(root) / "cereal" / key
        self.channel, self.settings = channel, settings

    def path(self, recording: CerealRecording) -> Path:
        return self.folder / f"{recording.id.replace('/', '__')}.npz"

    def load(self, recording: CerealRecording) -> RecordingFeatures:
        """The recording's features: from the cache when fresh, else computed and stored."""
        path, inputs = self.path(recording), fingerprint(self.dataset_root, recording.paths)
        if path.is_file():
            with np.load(path, allow_pickle=False) as z:
                if str(z["fingerprint"]) == inputs:
                    return _from_arrays(z)
            log.info("%s: input files changed, recomputing its features", recording.id)
        features = extract_recording(recording, self.channel, self.settings)
        self.folder.mkdir(parents=True, exist_ok=True)
        save_npz(
            path,
            fingerprint=np.array(inputs),
            id=np.array(features.id),
            subject=np.array(features.subject),
            times_s=features.times_s,
            audio=features.audio,
            pose=features.pose,
            pairs=np.array(features.pairs, dtype=str).reshape(-1, 2),
            labels=features.labels,
        )
        return features


def _from_arrays(z) -> RecordingFeatures:
    return RecordingFeatures(
        id=str(z["id"]),
        subject=str(z["subject"]),
        times_s=z["times_s"],
        audio=z["audio"],
        pose=z["pose"],
        pairs=tuple(tuple(str(n) for n in p) for p in z["pairs"]),
        labels=z["labels"],
    )


def label_counts(recordings: list[RecordingFeatures], classes: tuple[str, ...] = CLASSES) -> dict[str, int]:
    """Frames per class (of ``classes``, the recordings' label order) over ``recordings``."""
    counts = np.bincount(np.concatenate([r.labels for r in recordings]), minlength=len(classes))
    return dict(zip(classes, counts.tolist(), strict=True))


def relabelled(recording: RecordingFeatures, classes: tuple[str, ...]) -> RecordingFeatures:
    """``recording`` with its frame labels (of `CLASSES`) mapped onto ``classes``, which must hold
    garbage: a label not among them becomes garbage."""
    mapping = np.array([classes.index(c) if c in classes else classes.index(GARBAGE) for c in CLASSES])
    return replace(recording, labels=mapping[recording.labels])
