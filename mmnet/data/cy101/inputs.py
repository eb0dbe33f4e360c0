"""One recording's model inputs, made from raw data the way the feature cache made the training rows.

For inference (`mmnet.predict`): a CY101 execution folder, or the decoded streams a robot holds in
memory (`RawRecording`), become the arrays a categorization model reads, following a checkpoint's
`~mmnet.spec.Spec.preprocessing` (behavior, frame count, feature settings) and normalised with its
`~mmnet.spec.Spec.normalizer` (the training statistics of its fold). A folder goes through the very code
that built the cache (`mmnet.data.cy101.features.extract`), so its inputs equal the cached row's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mmnet.data.cy101.behaviors import behavior
from mmnet.data.cy101.features import (
    FEATURE_VERSION,
    ExplorationFeatures,
    extract,
    haptic,
    log_mel_delta,
    video_from_images,
)
from mmnet.data.cy101.layout import N_JOINTS, read_audio, read_frame, read_torques, recording_at
from mmnet.data.normalize import Standardizer
from mmnet.data.problems import DatasetError, InvalidFile, Problem

VISION = "vision"


@dataclass(frozen=True)
class RawRecording:
    """One behavior's streams as arrays; a stream that was not recorded is None.

    Attributes:
        frames: uint8 RGB ``[N, H, W, 3]`` camera frames at 10 fps, in time order.
        audio: ``[S]`` mono samples (CY101's channel 0), any float scale the microphone gives.
        audio_rate_hz: the samples' rate (Hz); resampled to the features' rate when it differs.
        torque_times_s: ``[M]`` increasing sample times (s) of ``torques``.
        torques: ``[M, 7]`` joint torques (N m).
    """

    frames: np.ndarray | None = None
    audio: np.ndarray | None = None
    audio_rate_hz: float | None = None
    torque_times_s: np.ndarray | None = None
    torques: np.ndarray | None = None


@dataclass(frozen=True)
class Preprocessing:
    """A checkpoint's `~mmnet.spec.Spec.preprocessing`, checked."""

    behavior: str
    n_frames: int
    settings: ExplorationFeatures

    @classmethod
    def of(cls, preprocessing: dict, where: str) -> Preprocessing:
        """Raises ValueError naming ``where`` (the checkpoint) for preprocessing this code cannot repeat:
        none recorded, another dataset's, or features of another `FEATURE_VERSION`."""
        if preprocessing.get("dataset") != "cy101":
            raise ValueError(
                f"{where}: expected a model trained on CY101 recordings whose checkpoint records its "
                f"preprocessing (dataset cy101, behavior, frame count, feature settings); it records "
                f"{preprocessing or 'none'}"
            )
        if preprocessing["feature_version"] != FEATURE_VERSION:
            raise ValueError(
                f"{where}: its features are of version {preprocessing['feature_version']}, this mmnet makes "
                f"version {FEATURE_VERSION}: retrain it, or predict with the mmnet that trained it"
            )
        settings = ExplorationFeatures(**preprocessing["features"])
        return cls(preprocessing["behavior"], int(preprocessing["n_frames"]), settings)


def read_folder(folder: Path | str, prep: Preprocessing, wanted: list[str]) -> tuple[dict, list[Problem]]:
    """The unnormalised inputs of one execution folder, for the ``wanted`` modalities it holds.

    Returns:
        ``{modality: array}`` as the cache stores them, and the problems of the wanted modalities it lacks
        (kind ``missing``).

    Raises:
        DatasetError: for a stream present but unreadable, naming the file.
        FileNotFoundError: for a folder that is not a CY101 execution folder.
    """
    b = behavior(prep.behavior)
    recording, problems = recording_at(folder, b)
    invalid = [p for p in problems if p.kind == "invalid"]
    if invalid:
        raise DatasetError(invalid)
    present = {
        VISION: bool(recording.frames),
        "audio": recording.audio is not None and recording.audio_rate_hz is not None,
        "haptic": recording.haptic_duration_s is not None,
    }
    usable = tuple(m for m in wanted if present.get(m))
    try:
        features = extract(recording, usable, prep.n_frames, prep.settings)
    except InvalidFile as error:
        raise DatasetError([Problem(recording.id, error.path, error.expected)]) from None
    return features, [p for p in problems if p.kind == "missing"]


def read_streams(folder: Path | str, prep: Preprocessing, wanted: list[str]) -> RawRecording:
    """The decoded streams of one execution folder (the ``wanted`` ones it holds), as a robot would hold
    them: frames decoded as the cache decodes them (`~mmnet.data.cy101.layout.read_frame` at the target
    size), so that `from_arrays` of them equals `read_folder` of the folder.

    Raises:
        DatasetError: for a stream present but unreadable, naming the file.
        FileNotFoundError: for a folder that is not a CY101 execution folder of the behavior.
    """
    recording, problems = recording_at(folder, behavior(prep.behavior))
    invalid = [p for p in problems if p.kind == "invalid"]
    if invalid:
        raise DatasetError(invalid)
    size = (prep.settings.video_width, prep.settings.video_height)
    streams: dict = {}
    try:
        if VISION in wanted and recording.frames:
            streams["frames"] = np.stack([read_frame(path, size) for path in recording.frames])
        if "audio" in wanted and recording.audio is not None:
            streams["audio"], streams["audio_rate_hz"] = read_audio(recording.audio)
        if "haptic" in wanted and recording.haptic_duration_s is not None:
            streams["torque_times_s"], streams["torques"] = read_torques(recording.torques)
    except InvalidFile as error:
        raise DatasetError([Problem(recording.id, error.path, error.expected)]) from None
    return RawRecording(**streams)


def from_arrays(raw: RawRecording, prep: Preprocessing, wanted: list[str]) -> dict:
    """The unnormalised inputs of in-memory streams, for the ``wanted`` modalities ``raw`` holds.

    Raises:
        ValueError: for a stream of the wrong shape, type or rate, saying what was expected.
    """
    lengths = prep.settings.lengths(prep.n_frames)
    out = {}
    if VISION in wanted and raw.frames is not None:
        out[VISION] = video_from_images(raw.frames, prep.n_frames, prep.settings)
    if "audio" in wanted and raw.audio is not None:
        samples = np.asarray(raw.audio, dtype=np.float32)
        if samples.ndim != 1 or samples.size == 0 or not raw.audio_rate_hz or raw.audio_rate_hz <= 0:
            raise ValueError(
                f"audio must be mono samples [S] with a positive audio_rate_hz, got shape {samples.shape} "
                f"at {raw.audio_rate_hz} Hz"
            )
        out["audio"] = log_mel_delta(samples, float(raw.audio_rate_hz), lengths["audio"], prep.settings)
    if "haptic" in wanted and raw.torques is not None:
        t_s, torques = checked_torques(raw.torque_times_s, raw.torques)
        out["haptic"] = haptic(t_s, torques, lengths["haptic"])
    return out


def checked_torques(
    torque_times_s, torques, at_least: int = 2, after: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Sample times ``[M]`` and joint torques ``[M, 7]`` as float64.

    Args:
        at_least: the fewest samples accepted.
        after: the time of the sample before these (a stream's previous chunk): the first must be later.

    Raises:
        ValueError: for other shapes, fewer samples, or times that do not increase.
    """
    t_s, values = np.asarray(torque_times_s, dtype=np.float64), np.asarray(torques, dtype=np.float64)
    if values.ndim != 2 or values.shape[1] != N_JOINTS or t_s.shape != (len(values),) or len(t_s) < at_least:
        raise ValueError(
            f"torques must be [M, {N_JOINTS}] with M >= {at_least} sample times torque_times_s [M], got "
            f"{list(values.shape)} and {list(t_s.shape)}"
        )
    if np.any(np.diff(t_s if after is None else np.concatenate([[after], t_s])) <= 0):
        raise ValueError("torque_times_s must increase" + ("" if after is None else ", across chunks too"))
    return t_s, values


def normalise(inputs: dict, normalizer: dict) -> dict:
    """Each input standardised with its training statistics, as the datamodule does (vision stays uint8:
    the model normalises it)."""
    return {
        name: x if name == VISION else Standardizer.from_dict(normalizer[name])(x)
        for name, x in inputs.items()
    }
