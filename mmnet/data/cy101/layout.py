"""Reader of the raw CY101 layout (Sinapov et al. 2014), as the public loaders read it.

```
<root>/rc_data/<object>/trial_<t>/exec_<k>/<behavior>/hearing/<timestamp>.wav     stereo, channel 0 used
<root>/rc_data/<object>/trial_<t>/exec_<k>/<behavior>/proprioception/ttrq0.txt    ns timestamp + 7 torques
<root>/rc_data/<object>/trial_<t>/exec_<k>/<behavior>/proprioception/cpos0.txt    ns timestamp + x, y, z
<root>/vision_data_part<1..4>/<object>/trial_<t>/exec_<k>/<behavior>/*.jpg        10 fps, sorted file order
```

Behavior folders are matched as whole path components (``poke`` is inside ``tin_pokemon``); the category
is the object name's part before the first ``_``; ``no_object`` is skipped. Reading is two plain steps,
as in lhotse: `find_recordings` indexes the folders, `validate` checks each stream (cheap checks only:
file headers, not full decodes); the stream readers at the bottom do the full reads that features need
and raise `InvalidFile` naming the path.
"""

from __future__ import annotations

import logging
import re
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import simplejpeg
import soundfile

from mmnet.data.cy101.behaviors import BY_FOLDER, EXTRA_FOLDERS, VIDEO_RATE_HZ, Behavior
from mmnet.data.problems import InvalidFile, OnBad, Problem, triage
from mmnet.data.wav import wav_truncation

log = logging.getLogger(__name__)

NO_OBJECT = "no_object"
N_JOINTS = 7


@dataclass(frozen=True)
class Recording:
    """One execution of one behavior on one object: paths, rates and durations of its streams.

    Streams a behavior does not record (``look`` has vision only) are None.
    """

    object: str
    category: str
    behavior: str
    folder: str
    trial: int
    execution: int
    frames: tuple[Path, ...]
    audio: Path | None
    torques: Path | None
    positions: Path | None
    video_rate_hz: float = VIDEO_RATE_HZ
    audio_rate_hz: float | None = None
    haptic_rate_hz: float | None = None
    audio_duration_s: float | None = None
    haptic_duration_s: float | None = None

    @property
    def id(self) -> str:
        return f"{self.object}/trial_{self.trial}/exec_{self.execution}/{self.folder}"

    @property
    def video_duration_s(self) -> float:
        return len(self.frames) / self.video_rate_hz


@dataclass(frozen=True)
class Index:
    """The recordings of a dataset root for some behaviors, and the ones left out with why."""

    root: Path
    recordings: tuple[Recording, ...]
    skipped: tuple[Problem, ...] = ()
    invalid: tuple[Problem, ...] = ()
    """Invalid recordings left out and not yet reported (`read_cy101`'s ``defer_invalid``): the feature
    cache raises them with what its full read finds."""

    def summary(self) -> dict:
        by_behavior: dict[str, int] = defaultdict(int)
        for r in self.recordings:
            by_behavior[r.behavior] += 1
        return {
            "root": str(self.root),
            "recordings": len(self.recordings),
            "objects": len({r.object for r in self.recordings}),
            "categories": len({r.category for r in self.recordings}),
            "by_behavior": dict(by_behavior),
            "skipped": [p.as_dict() for p in self.skipped],
        }


def category_of(object_name: str) -> str | None:
    """``ball_base`` -> ``ball``; None where the name has no ``<category>_`` prefix."""
    category, sep, rest = object_name.partition("_")
    return category if sep and category and rest else None


def _number(name: str, prefix: str) -> int | None:
    tail = name.removeprefix(prefix)
    return int(tail) if name.startswith(prefix) and tail.isdigit() else None


def _executions(object_dir: Path) -> dict[tuple[int, int], Path]:
    """(trial, execution) -> exec folder under one object folder."""
    found = {}
    for trial_dir in sorted(object_dir.glob("trial_*")):
        trial = _number(trial_dir.name, "trial_")
        for exec_dir in sorted(trial_dir.glob("exec_*")):
            execution = _number(exec_dir.name, "exec_")
            if trial is not None and execution is not None and exec_dir.is_dir():
                found[trial, execution] = exec_dir
    return found


def _object_dirs(parent: Path) -> list[Path]:
    return sorted(p for p in parent.iterdir() if p.is_dir() and not p.name.startswith("."))


def find_recordings(root: Path, behaviors: list[Behavior]) -> tuple[list[Recording], list[Problem]]:
    """Index the recordings of ``behaviors`` under a CY101 root.

    Returns:
        The recordings found, and the problems met while indexing (bad object names, unknown behavior
        folders, a recording with no folder on one side).

    Raises:
        FileNotFoundError: when ``root`` holds no ``rc_data`` nor any ``vision_data_part*`` folder.
    """
    root = Path(root)
    rc_data = root / "rc_data"
    vision_parts = sorted(p for p in root.glob("vision_data_part*") if p.is_dir())
    if not rc_data.is_dir() and not vision_parts:
        raise FileNotFoundError(
            f"{root}: not a CY101 root; expected {rc_data} and {root}/vision_data_part{{1..4}}/ folders"
        )
    wanted = {b.folder: b for b in behaviors}
    problems: list[Problem] = []
    # (object, trial, execution, folder) -> {"rc": dir, "vision": dir}
    sides: dict[tuple[str, int, int, str], dict[str, Path]] = defaultdict(dict)
    tops = [("rc", rc_data)] if rc_data.is_dir() else []
    tops += [("vision", part) for part in vision_parts]
    for side, top in tops:
        for object_dir in _object_dirs(top):
            name = object_dir.name
            if name == NO_OBJECT:
                continue
            if category_of(name) is None:
                problems.append(Problem(name, object_dir, "an object folder named <category>_<name>"))
                continue
            for (trial, execution), exec_dir in _executions(object_dir).items():
                for behavior_dir in sorted(p for p in exec_dir.iterdir() if p.is_dir()):
                    folder = behavior_dir.name
                    if folder in wanted:
                        sides[name, trial, execution, folder][side] = behavior_dir
                    elif folder not in BY_FOLDER and folder not in EXTRA_FOLDERS and side == "rc":
                        known = ", ".join(sorted(BY_FOLDER) + sorted(EXTRA_FOLDERS))
                        problems.append(
                            Problem(
                                f"{name}/trial_{trial}/exec_{execution}/{folder}",
                                behavior_dir,
                                f"a behavior folder ({known})",
                            )
                        )

    recordings = []
    for (name, trial, execution, folder), dirs in sorted(sides.items()):
        recording, missing = _recording(root, name, trial, execution, wanted[folder], dirs)
        recordings.append(recording)
        problems.extend(missing)
    return recordings, problems


def _recording(
    root: Path, name: str, trial: int, execution: int, behavior: Behavior, dirs: dict[str, Path]
) -> tuple[Recording, list[Problem]]:
    """One recording from its ``rc`` and ``vision`` behavior folders (either may be absent), and the
    problems of a missing side."""
    rec_id = f"{name}/trial_{trial}/exec_{execution}/{behavior.folder}"
    rc_dir, vision_dir = dirs.get("rc"), dirs.get("vision")
    frames = tuple(sorted(vision_dir.glob("*.jpg"))) if vision_dir else ()
    audio = torques = positions = None
    if rc_dir is not None:
        wavs = sorted((rc_dir / "hearing").glob("*.wav"))
        audio = wavs[0] if wavs else None
        torques = rc_dir / "proprioception" / "ttrq0.txt"
        positions = rc_dir / "proprioception" / "cpos0.txt"
    recording = Recording(
        name, category_of(name) or "", behavior.name, behavior.folder, trial, execution, frames, audio,
        torques, positions,
    )  # fmt: skip
    problems = []
    if not frames and "vision" in behavior.modalities:
        where = vision_dir if vision_dir is not None else root / "vision_data_part*" / rec_id
        problems.append(Problem(rec_id, where, "a folder of *.jpg frames", "missing"))
    if rc_dir is None and set(behavior.modalities) & {"audio", "haptic"}:
        rc_where = root / "rc_data" / rec_id
        problems.append(Problem(rec_id, rc_where, "a folder with hearing/ and proprioception/", "missing"))
    return recording, problems


def recording_at(folder: Path | str, behavior: Behavior) -> tuple[Recording, list[Problem]]:
    """The recording of one execution folder of ``behavior``, on either side of a CY101 root:
    ``<root>/rc_data/<object>/trial_<t>/exec_<k>/<behavior>`` (its frames are then found under
    ``<root>/vision_data_part*/`` at the same place, as `find_recordings` pairs them) or the
    ``vision_data_part*`` folder itself; validated as `validate` does (rates and durations filled in).

    Returns:
        The recording, and its problems (a missing side, unreadable streams).

    Raises:
        FileNotFoundError: for a folder that is not ``.../<object>/trial_<t>/exec_<k>/<behavior folder>``
            under ``rc_data`` or ``vision_data_part*``.
    """
    folder = Path(folder)
    parts = folder.resolve().parts
    expected = (
        f"{folder}: expected a CY101 execution folder of {behavior.name}, <root>/rc_data/<object>/"
        f"trial_<t>/exec_<k>/{behavior.folder} (or the same under <root>/vision_data_part*)"
    )
    if len(parts) < 6 or parts[-1] != behavior.folder:
        raise FileNotFoundError(expected)
    trial, execution, side = _number(parts[-3], "trial_"), _number(parts[-2], "exec_"), parts[-5]
    if trial is None or execution is None or not (side == "rc_data" or side.startswith("vision_data_part")):
        raise FileNotFoundError(expected)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such folder (a CY101 execution folder of {behavior.name})")
    root, name, place = Path(*parts[:-5]), parts[-4], Path(*parts[-4:])
    dirs = {}
    if (root / "rc_data" / place).is_dir():
        dirs["rc"] = root / "rc_data" / place
    vision = [p / place for p in sorted(root.glob("vision_data_part*")) if (p / place).is_dir()]
    if vision:
        dirs["vision"] = vision[0]
    recording, problems = _recording(root, name, trial, execution, behavior, dirs)
    filled, invalid = validate(recording, behavior)
    return filled, problems + invalid


def _jpeg_complete(path: Path) -> bool:
    """A JPEG starts with the SOI marker and ends with EOI; a cut-off write lacks the latter."""
    size = path.stat().st_size
    if size < 4:
        return False
    with path.open("rb") as f:
        start = f.read(2)
        f.seek(-2, 2)
        return start == b"\xff\xd8" and f.read(2) == b"\xff\xd9"


def _first_last_ns(path: Path) -> tuple[int, int, int]:
    """First and last timestamp (ns) and line count of a proprioception file."""
    lines = path.read_bytes().split(b"\n")
    lines = [line for line in lines if line.strip()]
    if not lines:
        raise InvalidFile(path, "tab-separated lines: a nanosecond timestamp, then values")
    try:
        return int(lines[0].split(b"\t")[0]), int(lines[-1].split(b"\t")[0]), len(lines)
    except ValueError:
        raise InvalidFile(path, "an integer nanosecond timestamp at the start of each line") from None


def validate(recording: Recording, behavior: Behavior) -> tuple[Recording, list[Problem]]:
    """Check one recording's streams cheaply and fill in its rates and durations.

    Returns:
        The recording with rates and durations set, and its problems (empty when it is usable).
    """
    problems = []

    def problem(path: Path, expected: str, kind: str = "invalid") -> None:
        problems.append(Problem(recording.id, path, expected, kind))  # type: ignore[arg-type]

    for frame in recording.frames:  # a recording without frames was reported by find_recordings
        if not _jpeg_complete(frame):
            problem(frame, "a complete JPEG image (SOI ... EOI markers)")

    audio_rate = audio_duration = haptic_rate = haptic_duration = None
    if "audio" in behavior.modalities and recording.torques is not None:
        hearing = recording.torques.parent.parent / "hearing"
        if recording.audio is None:
            problem(hearing / "<timestamp>.wav", "one .wav file", "missing")
        else:
            try:
                if (why := wav_truncation(recording.audio)) is not None:
                    problem(recording.audio, why)
                else:
                    info = soundfile.info(str(recording.audio))
                    audio_rate, audio_duration = float(info.samplerate), info.frames / info.samplerate
                    if info.frames == 0:
                        problem(recording.audio, "audio samples (the file has none)")
            except (RuntimeError, soundfile.LibsndfileError) as error:
                problem(recording.audio, f"a readable WAVE file ({error})")
    if "haptic" in behavior.modalities and recording.torques is not None:
        for path in (recording.torques, recording.positions):
            if not path.is_file():
                problem(path, "a proprioception file", "missing")
        if recording.torques.is_file():
            try:
                first, last, n = _first_last_ns(recording.torques)
                haptic_duration = (last - first) / 1e9
                if n < 2 or haptic_duration <= 0:
                    problem(recording.torques, "at least two lines with increasing timestamps")
                else:
                    haptic_rate = (n - 1) / haptic_duration
            except InvalidFile as error:
                problem(error.path, error.expected)
    filled = Recording(
        **{
            **recording.__dict__,
            "audio_rate_hz": audio_rate,
            "audio_duration_s": audio_duration,
            "haptic_rate_hz": haptic_rate,
            "haptic_duration_s": haptic_duration,
        }
    )
    return filled, problems


def read_cy101(
    root: Path | str, behaviors: list[Behavior], on_bad: OnBad = "error", defer_invalid: bool = False
) -> Index:
    """Index and validate a CY101 root for the given behaviors.

    Recordings with a missing file are skipped with a warning naming them; invalid content raises
    `mmnet.data.problems.DatasetError` naming every offending path, unless ``on_bad == "skip"``.
    ``defer_invalid`` (with ``on_bad == "error"``): the invalid recordings are left out and kept in
    ``Index.invalid`` instead, for `mmnet.data.cy101.cache.FeatureCache.load` to raise together with what
    its full read of the others finds, so that one error names every offending file.
    """
    root = Path(root)
    recordings, problems = find_recordings(root, behaviors)
    by_name = {b.name: b for b in behaviors}
    checked = []
    for recording in recordings:
        filled, found = validate(recording, by_name[recording.behavior])
        checked.append(filled)
        problems.extend(found)
    deferred = [p for p in problems if p.kind == "invalid"] if defer_invalid and on_bad == "error" else []
    skipped = triage([p for p in problems if p not in deferred], on_bad)
    bad_ids = {p.recording for p in (*skipped, *deferred)}
    kept = tuple(r for r in checked if r.id not in bad_ids and r.object not in bad_ids)
    if not kept:
        triage(deferred, on_bad)  # raises for the invalid ones, if any
        raise FileNotFoundError(f"{root}: no usable recordings of {', '.join(by_name)}")
    return Index(root, kept, tuple(skipped), tuple(deferred))


# Stream readers: the full reads that features need. Each raises InvalidFile naming the path.


def _where(error: ValueError) -> str:
    """Where numpy's ``loadtxt`` found a bad line, in mmnet's words (its own message advises ``usecols``)."""
    message = str(error)
    if match := re.search(r"number of columns changed from \d+ to (\d+) at row (\d+)", message):
        return f" (line {match[2]} has {match[1]} columns)"
    if match := re.search(r"could not convert string '(.*)' to \w+ at row (\d+)", message):
        return f" (line {int(match[2]) + 1} holds {match[1]!r}, not a number)"
    return ""


def read_torques(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read ``ttrq0.txt``.

    Returns:
        ``t_s`` ``[N]`` seconds from the first line, and ``torques`` ``[N, 7]`` float32 joint torques.
    """
    try:
        table = np.loadtxt(path, delimiter="\t", dtype=np.float64, ndmin=2)
    except ValueError as error:
        raise InvalidFile(
            path, f"tab-separated lines of a timestamp and {N_JOINTS} torques{_where(error)}"
        ) from None
    if table.shape[1] != 1 + N_JOINTS:
        raise InvalidFile(
            path,
            f"{1 + N_JOINTS} tab-separated columns (timestamp + {N_JOINTS} torques), found {table.shape[1]}",
        )
    if not np.isfinite(table).all():
        row = int(np.flatnonzero(~np.isfinite(table).all(axis=1))[0]) + 1
        raise InvalidFile(path, f"finite numbers (line {row} holds NaN or inf)")
    # float64 cannot hold ns since the epoch exactly: reread the first stamp as an integer
    first = next(
        line for line in path.read_bytes().splitlines() if line.strip() and not line.startswith(b"#")
    )
    try:
        t0 = int(first.split(b"\t")[0])
    except ValueError:
        stamp = first.split(b"\t")[0].decode(errors="replace")
        raise InvalidFile(
            path, f"integer nanosecond timestamps first on each line, found {stamp!r}"
        ) from None
    t_s = (table[:, 0] - float(t0)) / 1e9
    return t_s, table[:, 1:].astype(np.float32)


def read_audio(path: Path) -> tuple[np.ndarray, float]:
    """Read channel 0 of a wav: samples ``[N]`` float32 in [-1, 1] and the file's sample rate in Hz."""
    try:
        samples, rate = soundfile.read(str(path), dtype="float32", always_2d=True)
    except (RuntimeError, soundfile.LibsndfileError) as error:
        raise InvalidFile(path, f"a readable WAVE file ({error})") from None
    if samples.shape[0] == 0:
        raise InvalidFile(path, "audio samples (the file has none)")
    return samples[:, 0], float(rate)


def read_frame(path: Path, min_size: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Decode one frame to RGB uint8 ``[H, W, 3]``.

    Args:
        min_size: (width, height) the caller will resize to; a JPEG at least twice as large is decoded at
            half resolution (DCT scaling: about 3x faster, and the same as decoding then downsampling).

    Raises:
        InvalidFile: for a file libjpeg cannot decode or reports as corrupt (strict decoding: a frame with
            intact markers but damaged data is corrupt, not a frame with grey stripes).
    """
    try:
        data = path.read_bytes()
        height, width, _, _ = simplejpeg.decode_jpeg_header(data)
        half = (-(-width // 2), -(-height // 2))
        # libjpeg scales by M/8: asking for at least half the size gives exactly its 1/2 DCT-scaled decode
        reduce = min_size != (0, 0) and half[0] >= min_size[0] and half[1] >= min_size[1]
        scale = {"min_width": half[0], "min_height": half[1]} if reduce else {}
        return simplejpeg.decode_jpeg(data, colorspace="RGB", strict=True, **scale)
    except (ValueError, OSError) as error:
        raise InvalidFile(path, f"a decodable JPEG image ({error})") from None
