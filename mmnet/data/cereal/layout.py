"""Reader of the 'making cereal' layout (Pieropan et al. 2014): audio, object poses and .ass labels.

```
<root>/<subject>/<recording>/audio.wav              16 kHz, 4 channels, 32-bit PCM (the Kinect array)
<root>/<subject>/<recording>/audio_timestamps.tsv   "first_sample\ttime_s": one line per audio block
<root>/<subject>/<recording>/poses.tsv              "time_s\tobject\tx\ty\tz\tqw\tqx\tqy\tqz"
<root>/<subject>/<recording>/labels.ass             Advanced SubStation Alpha subtitles
```

- ``audio.wav``: its rate and channel count are read from the header; channel 0 is used by default.
- ``audio_timestamps.tsv``: the index of a block's first sample and its time on the recording clock (s);
  the generator writes one line per 512-sample block, the reader accepts any block size. Sample times are
  interpolated linearly between blocks and extrapolated at the file's sample rate beyond them.
- ``poses.tsv``: one line per object per video frame (30 Hz, own timestamps on the recording clock, with
  jitter and occasional gaps); position in metres (camera frame), unit quaternion ``(w, x, y, z)``.
  Objects are named ``<role>_<instance>`` with role in `ROLES`, exactly one object per role.
- ``labels.ass``: the ``[Events]`` section's ``Format:`` line names the columns (Start, End and Text are
  found by name; Text is the last and may hold commas); each ``Dialogue:`` line is one sub-action, times
  ``H:MM:SS.cc`` from the first video frame (the earliest pose timestamp). Texts are matched to
  `SUB_ACTIONS` case-insensitively, with override tags dropped and whitespace normalised.

Any two levels of folders holding these files are a subject and a recording (the generator names them
``s01``.., ``r01``..; the reader needs no naming); hidden folders are ignored.
Reading is two plain steps, as in lhotse: `find_recordings` indexes the folders, `validate` checks each
stream (the wav header only; the small text files whole) and fills in rates and spans; the readers below
do the full reads and raise `InvalidFile` naming the path and line. All times are float64 seconds.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
import soundfile

from mmnet.data.cereal.labels import parse_ass, read_audio_blocks, read_pose_table
from mmnet.data.problems import InvalidFile, OnBad, Problem, triage
from mmnet.data.wav import wav_truncation

SUB_ACTIONS = (
    "open milk box",
    "pour milk",
    "close milk box",
    "open cereal box",
    "pour cereals",
    "close cereal box",
)
GARBAGE = "garbage"
CLASSES = SUB_ACTIONS + (GARBAGE,)
LABEL_SETS: dict[str, tuple[str, ...]] = {"all": CLASSES, "pour": ("pour milk", "pour cereals", GARBAGE)}
"""``data.labels``: the 6 sub-actions and garbage, or the paper's 3-class problem of its Table III (pour
milk, pour cereals, and everything else as garbage)."""
ROLES = ("cereal", "cup", "milk")
ACTION_PAIR: dict[str, tuple[str, str]] = {
    "open milk box": ("cup", "milk"),
    "pour milk": ("cup", "milk"),
    "close milk box": ("cup", "milk"),
    "open cereal box": ("cereal", "cup"),
    "pour cereals": ("cereal", "cup"),
    "close cereal box": ("cereal", "cup"),
}
"""The object roles (sorted) each sub-action involves, for the paper's pair-specific models."""

AUDIO_FILE = "audio.wav"
AUDIO_TIMES_FILE = "audio_timestamps.tsv"
POSES_FILE = "poses.tsv"
LABELS_FILE = "labels.ass"
FILES = (AUDIO_FILE, AUDIO_TIMES_FILE, POSES_FILE, LABELS_FILE)
VIDEO_RATE_HZ = 30.0
"""The Kinect's nominal frame rate; the pose timestamps are what counts."""


@dataclass(frozen=True)
class CerealRecording:
    """One recording of one subject making cereal; `validate` fills in everything after ``folder``.

    Attributes:
        subject: the first-level folder's name (``s01``).
        name: the second-level folder's name (``r03``).
        folder: the recording's folder.
        sample_rate_hz: the wav's stated sample rate.
        channels: the wav's channel count.
        n_samples: samples per channel.
        objects: the tracked objects' names, sorted (``cereal_1``, ``cup_4``, ``milk_2``).
        video_span_s: first and last pose timestamp on the recording clock.
        audio_span_s: times of the first sample and just after the last on the recording clock.
    """

    subject: str
    name: str
    folder: Path
    sample_rate_hz: float | None = None
    channels: int | None = None
    n_samples: int | None = None
    objects: tuple[str, ...] = ()
    video_span_s: tuple[float, float] | None = None
    audio_span_s: tuple[float, float] | None = None

    @property
    def id(self) -> str:
        return f"{self.subject}/{self.name}"

    @property
    def audio(self) -> Path:
        return self.folder / AUDIO_FILE

    @property
    def audio_times(self) -> Path:
        return self.folder / AUDIO_TIMES_FILE

    @property
    def poses(self) -> Path:
        return self.folder / POSES_FILE

    @property
    def labels(self) -> Path:
        return self.folder / LABELS_FILE

    @property
    def paths(self) -> tuple[Path, ...]:
        """The four files, in `FILES` order."""
        return tuple(self.folder / name for name in FILES)

    @property
    def duration_s(self) -> float:
        """Length of the interval both streams cover (the paper discards the rest); needs `validate`."""
        if self.video_span_s is None or self.audio_span_s is None:
            raise ValueError(f"{self.id}: spans unknown; pass the recording through validate() first")
        start = max(self.video_span_s[0], self.audio_span_s[0])
        return max(0.0, min(self.video_span_s[1], self.audio_span_s[1]) - start)


class PoseTrack(NamedTuple):
    """One object's trajectory: ``times_s`` ``[F]``, ``position_m`` ``[F, 3]``, ``quaternion`` ``[F, 4]``.

    The quaternion is unit, ordered (w, x, y, z); positions are in the camera frame.
    """

    times_s: np.ndarray
    position_m: np.ndarray
    quaternion: np.ndarray


@dataclass(frozen=True)
class Segment:
    """One labelled sub-action, times in seconds on the recording clock; ``label`` is in `SUB_ACTIONS`."""

    start_s: float
    end_s: float
    label: str


def role_of(object_name: str) -> str | None:
    """``milk_2`` -> ``milk``; None where the name is not ``<role>_<instance>`` with a known role."""
    role, sep, instance = object_name.partition("_")
    return role if sep and instance and role in ROLES else None


def find_recordings(root: Path | str) -> list[CerealRecording]:
    """Index the folders ``<root>/<subject>/<recording>/`` that hold any of `FILES`.

    Raises:
        FileNotFoundError: when ``root`` is not a folder or holds no recording folder.
    """
    root = Path(root)
    layout = f"<root>/<subject>/<recording>/{{{', '.join(FILES)}}}"
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: not a folder; expected a cereal root {layout}")
    recordings = [
        CerealRecording(subject_dir.name, folder.name, folder)
        for subject_dir in _subfolders(root)
        for folder in _subfolders(subject_dir)
        if any((folder / name).is_file() for name in FILES)
    ]
    if not recordings:
        raise FileNotFoundError(f"{root}: no recordings; expected {layout}")
    return recordings


def _subfolders(parent: Path) -> list[Path]:
    return sorted(p for p in parent.iterdir() if p.is_dir() and not p.name.startswith("."))


def validate(
    recordings: Sequence[CerealRecording], on_bad: OnBad = "error"
) -> tuple[list[CerealRecording], list[Problem]]:
    """Check each recording's four files and fill in its rates, objects and spans.

    Missing files are skipped with a warning; invalid content raises unless ``on_bad == "skip"``.

    Returns:
        The usable recordings (filled copies), and the problems of the recordings left out.

    Raises:
        mmnet.data.problems.DatasetError: naming every invalid file, when ``on_bad == "error"``.
    """
    checked, problems = [], []
    for recording in recordings:
        missing = [
            Problem(recording.id, recording.folder / name, f"a {name} file", "missing")
            for name in FILES
            if not (recording.folder / name).is_file()
        ]
        if missing:
            problems += missing
            continue
        try:
            checked.append(_checked(recording))
        except InvalidFile as error:
            problems.append(Problem(recording.id, error.path, error.expected))
    skipped = triage(problems, on_bad)
    bad = {p.recording for p in skipped}
    return [r for r in checked if r.id not in bad], skipped


def _checked(recording: CerealRecording) -> CerealRecording:
    """The recording with its header facts filled in; raises `InvalidFile` on the first problem."""
    path = recording.audio
    if (why := wav_truncation(path)) is not None:
        raise InvalidFile(path, why)
    try:
        info = soundfile.info(str(path))
    except (RuntimeError, soundfile.LibsndfileError) as error:
        raise InvalidFile(path, f"a readable WAVE file ({error})") from None
    if info.frames == 0 or info.channels < 1:
        raise InvalidFile(path, "audio samples in at least one channel (the file has none)")
    first, times = read_audio_blocks(recording.audio_times, info.frames)
    ends = _sample_times(first, times, float(info.samplerate), np.array([0, info.frames]))
    tracks = _tracks(recording.poses)
    video_start = min(float(track.times_s[0]) for track in tracks.values())
    video_end = max(float(track.times_s[-1]) for track in tracks.values())
    read_labels(recording.labels, video_start)
    return replace(
        recording,
        sample_rate_hz=float(info.samplerate),
        channels=int(info.channels),
        n_samples=int(info.frames),
        objects=tuple(sorted(tracks)),
        video_span_s=(video_start, video_end),
        audio_span_s=(float(ends[0]), float(ends[1])),
    )


def read_audio(recording: CerealRecording, channel: int = 0) -> tuple[np.ndarray, float]:
    """Read one channel of ``audio.wav``.

    Returns:
        ``samples`` ``[N]`` float32 in [-1, 1], and the file's sample rate in Hz.
    """
    path = recording.audio
    try:
        samples, rate = soundfile.read(str(path), dtype="float32", always_2d=True)
    except (RuntimeError, soundfile.LibsndfileError) as error:
        raise InvalidFile(path, f"a readable WAVE file ({error})") from None
    if not 0 <= channel < samples.shape[1]:
        raise InvalidFile(path, f"a channel {channel} (the file has {samples.shape[1]})")
    if samples.shape[0] == 0:
        raise InvalidFile(path, "audio samples (the file has none)")
    return np.ascontiguousarray(samples[:, channel]), float(rate)


def read_audio_times(recording: CerealRecording) -> np.ndarray:
    """Time of every audio sample on the recording clock, ``[N]`` float64 seconds.

    Linear between the blocks of ``audio_timestamps.tsv``; before the first block and after the last, one
    sample period (the wav's stated rate) per sample.
    """
    try:
        info = soundfile.info(str(recording.audio))
    except (RuntimeError, soundfile.LibsndfileError) as error:
        raise InvalidFile(recording.audio, f"a readable WAVE file ({error})") from None
    first, times = read_audio_blocks(recording.audio_times, info.frames)
    return _sample_times(first, times, float(info.samplerate), np.arange(info.frames))


def _sample_times(first: np.ndarray, times: np.ndarray, rate_hz: float, index: np.ndarray) -> np.ndarray:
    inside = np.interp(index, first, times)
    before = times[0] + (index - first[0]) / rate_hz
    after = times[-1] + (index - first[-1]) / rate_hz
    return np.where(index < first[0], before, np.where(index > first[-1], after, inside))


def read_poses(recording: CerealRecording) -> dict[str, PoseTrack]:
    """Read ``poses.tsv``: one `PoseTrack` per object name, frames in time order."""
    return _tracks(recording.poses)


def _tracks(path: Path) -> dict[str, PoseTrack]:
    tracks = {name: PoseTrack(*arrays) for name, arrays in read_pose_table(path).items()}
    by_role: dict[str, list[str]] = {role: [] for role in ROLES}
    for name in tracks:
        role = role_of(name)
        if role is None:
            raise InvalidFile(path, f"object names <role>_<instance> with role in {ROLES}, found {name!r}")
        by_role[role].append(name)
    for role, names in by_role.items():
        if len(names) != 1:
            raise InvalidFile(path, f"exactly one {role} object, found {len(names)} ({', '.join(names)})")
    return tracks


def read_labels(path: Path, video_start_s: float | None = None) -> list[Segment]:
    """Read ``labels.ass`` into segments on the recording clock, sorted by start time.

    Args:
        path: the subtitle file.
        video_start_s: the first video frame's time on the recording clock (a validated recording's
            ``video_span_s[0]``); None reads it from the ``poses.tsv`` beside ``path`` (its earliest
            timestamp); 0 gives times from the first frame, as written.

    Raises:
        InvalidFile: naming the path and line of a malformed line, an unknown text or ``End <= Start``,
            or the ``poses.tsv`` beside it when that is needed and malformed.
    """
    if video_start_s is None:
        video_start_s = min(float(t[0][0]) for t in read_pose_table(Path(path).parent / POSES_FILE).values())
    segments = []
    for line, start_s, end_s, text in parse_ass(path):
        label = _normalised(text)
        if label not in SUB_ACTIONS:
            known = ", ".join(repr(s) for s in SUB_ACTIONS)
            raise InvalidFile(path, f"a sub-action text ({known}) on line {line}, found {text!r}")
        if end_s <= start_s:
            raise InvalidFile(path, f"End after Start on line {line} ({start_s:.2f} s -> {end_s:.2f} s)")
        segments.append(Segment(video_start_s + start_s, video_start_s + end_s, label))
    return sorted(segments, key=lambda s: s.start_s)


def _normalised(text: str) -> str:
    """Drop override tags (``{\\i1}``), turn ``\\N``, ``\\n``, ``\\h`` into spaces, lower-case."""
    text = re.sub(r"\{[^}]*\}", "", text)
    text = re.sub(r"\\[Nnh]", " ", text)
    return " ".join(text.split()).lower()


def frame_labels(segments: Sequence[Segment], times_s: np.ndarray) -> np.ndarray:
    """Class index (into `CLASSES`) at each time; a segment covers ``start_s <= t < end_s``.

    Times no segment covers get `GARBAGE`; where segments overlap, the one that started last wins
    (equal starts: the later in ``segments``), as a new sub-action takes over from one winding down.

    Args:
        segments: labelled sub-actions on the same clock as ``times_s``.
        times_s: ``[T]`` seconds.

    Returns:
        ``[T]`` int64 class indices.
    """
    times_s = np.asarray(times_s, dtype=np.float64)
    labels = np.full(times_s.shape, CLASSES.index(GARBAGE), dtype=np.int64)
    for segment in sorted(segments, key=lambda s: s.start_s):
        if segment.label not in SUB_ACTIONS:
            raise ValueError(f"unknown label {segment.label!r}; expected one of {SUB_ACTIONS}")
        labels[(times_s >= segment.start_s) & (times_s < segment.end_s)] = CLASSES.index(segment.label)
    return labels
