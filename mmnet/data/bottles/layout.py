"""Reader of the medicine-bottle layout (audio-visual robotic sorting, Sec. 6.2): one 6 s clip per action.

```
<root>/manifest.csv                                           file,content,fill,action,trial
<root>/<content_slug>/<fill_slug>/<action>/<trial:02d>.wav    mono WAVE, 16 kHz (the generator's), >= 6 s
```

- ``manifest.csv``: UTF-8 CSV with exactly the header ``file,content,fill,action,trial`` and one row per
  clip. ``file`` is relative to the root (``/``-separated, inside it); ``content`` is in `CONTENTS`;
  ``fill`` is in `FILLS` (the paper's 1/4, 2/4 and 3/4 of the bottle's capacity) for the 11 medicines and
  `EMPTY_FILL` (``"0"``) for the empty bottle, which has no fill level; ``action`` is in `ACTIONS`;
  ``trial`` is a non-negative integer. The manifest is what counts: the clips may be named any way; the
  generator names them as above (`clip_file`: ``red_dates/2of4/shake/07.wav``, ``empty/0/yaw/01.wav``).
- Each clip is a mono WAVE of at least ``duration_s`` (the paper records 6 s per action). The paper does
  not state its rate; the reader takes any rate from the header, the generator writes 16 kHz, the rate its
  VGGish baseline needs.
- Labels: the content (12 classes, the paper's Table 2) and the content at its fill (`CONTENT_FILLS`, 34
  classes, Table 3: the 11 medicines at 3 fills, and the empty bottle once, as Table 3 repeats its one
  score under every capacity).

Reading is two plain steps, as in lhotse: `find_clips` reads the manifest (a malformed one raises, naming
every bad line), `validate` reads every clip (they are small) and fills in its rate and length: a missing
clip is skipped with a warning; one that is unreadable, not mono, shorter than ``duration_s``, silent or
clipped is an error unless ``on_bad="skip"``.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path, PurePosixPath

import numpy as np
import soundfile

from mmnet.data.medicines import CONTENTS, FILLS_OF, content_fill
from mmnet.data.problems import DatasetError, InvalidFile, OnBad, Problem, triage
from mmnet.data.wav import wav_truncation

ACTIONS = ("yaw", "roll", "pitch", "shake")
DURATION_S = 6.0
SAMPLE_RATE_HZ = 16000
"""The generator's rate; the reader accepts any."""
MANIFEST = "manifest.csv"
MANIFEST_HEADER = ("file", "content", "fill", "action", "trial")
SILENT_PEAK = 1e-4
"""A clip whose every sample is within this of 0 (-80 dBFS, about 3 steps of 16-bit PCM) is silent."""
CLIP_LEVEL = 0.999
CLIP_RUN = 4
"""A clip with this many consecutive samples at ``|x| >= CLIP_LEVEL`` (full scale 1) is clipped."""


@dataclass(frozen=True)
class BottleClip:
    """One action on one bottle; `validate` fills in ``sample_rate`` and ``n_samples``.

    Attributes:
        id: ``<content_slug>/<fill_slug>/<action>/<trial:02d>``, from the labels (``pill/1of4/yaw/03``).
        path: the clip's WAVE file.
        content: in `CONTENTS`.
        fill: in `FILLS`, or `EMPTY_FILL` for the empty bottle.
        action: in `ACTIONS`.
        trial: the execution's number.
        sample_rate: the file's rate in Hz.
        n_samples: its length in samples.
    """

    id: str
    path: Path
    content: str
    fill: str
    action: str
    trial: int
    sample_rate: int | None = None
    n_samples: int | None = None

    @property
    def content_fill(self) -> str:
        """The class in `CONTENT_FILLS`."""
        return content_fill(self.content, self.fill)

    @property
    def duration_s(self) -> float:
        if self.sample_rate is None or self.n_samples is None:
            raise ValueError(f"{self.id}: length unknown; pass the clip through validate() first")
        return self.n_samples / self.sample_rate


def content_slug(content: str) -> str:
    return content.replace(" ", "_")


def fill_slug(fill: str) -> str:
    """``"1/4"`` -> ``"1of4"``; `EMPTY_FILL` stays ``"0"``."""
    return fill.replace("/", "of")


def clip_id(content: str, fill: str, action: str, trial: int) -> str:
    return f"{content_slug(content)}/{fill_slug(fill)}/{action}/{trial:02d}"


def clip_file(content: str, fill: str, action: str, trial: int) -> str:
    """The generator's name for a clip, relative to the root."""
    return clip_id(content, fill, action, trial) + ".wav"


def find_clips(root: Path | str) -> list[BottleClip]:
    """Read ``<root>/manifest.csv`` into clips, in its order (files are not opened: see `validate`).

    Raises:
        FileNotFoundError: when ``root`` is not a folder or has no manifest.
        mmnet.data.problems.DatasetError: naming every malformed line of the manifest (wrong header or
            field count, an unknown content, fill or action, a bad trial, a path outside the root, a
            repeated file or clip).
    """
    root = Path(root)
    manifest = root / MANIFEST
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: not a folder; expected a bottles root with {MANIFEST}")
    if not manifest.is_file():
        raise FileNotFoundError(f"{manifest}: missing; expected the clip list {','.join(MANIFEST_HEADER)}")
    lines = []
    try:
        with manifest.open(newline="", encoding="utf-8-sig") as f:
            reader = csv.reader(f)
            for row in reader:
                if any(field.strip() for field in row):
                    lines.append((reader.line_num, [field.strip() for field in row]))
    except (UnicodeDecodeError, csv.Error) as error:
        raise DatasetError([Problem(MANIFEST, manifest, f"a UTF-8 CSV file ({error})")]) from None
    header = tuple(lines[0][1]) if lines else ()
    if header != MANIFEST_HEADER:
        found = repr(",".join(header)) if lines else "an empty file"
        expected = f"the header line {','.join(MANIFEST_HEADER)!r}, found {found}"
        raise DatasetError([Problem(MANIFEST, manifest, expected)])
    clips, problems, seen = [], [], {}
    for line, row in lines[1:]:
        try:
            clip = _clip(root, line, row)
            for key in (clip.path, clip.id):
                if key in seen:
                    raise ValueError(f"one row per clip; line {line} repeats line {seen[key]} ({key})")
                seen[key] = line
            clips.append(clip)
        except ValueError as error:
            problems.append(Problem(f"{MANIFEST} line {line}", manifest, str(error)))
    if problems:
        raise DatasetError(problems, f"Fix these lines of {manifest}.")
    return clips


def _clip(root: Path, line: int, row: list[str]) -> BottleClip:
    """One manifest row; ValueError saying what was expected on ``line``."""
    if len(row) != len(MANIFEST_HEADER):
        raise ValueError(f"{len(MANIFEST_HEADER)} comma-separated fields on line {line}, found {len(row)}")
    file, content, fill, action, trial = row
    relative = PurePosixPath(file)
    if not file or relative.is_absolute() or ".." in relative.parts:
        raise ValueError(f"a file path inside the root on line {line}, found {file!r}")
    if content not in CONTENTS:
        raise ValueError(f"a content in {CONTENTS} on line {line}, found {content!r}")
    if fill not in FILLS_OF[content]:
        raise ValueError(f"a fill in {FILLS_OF[content]} for {content!r} on line {line}, found {fill!r}")
    if action not in ACTIONS:
        raise ValueError(f"an action in {ACTIONS} on line {line}, found {action!r}")
    if not (trial.isascii() and trial.isdigit()):
        raise ValueError(f"a trial number (0, 1, ...) on line {line}, found {trial!r}")
    number = int(trial)
    return BottleClip(clip_id(content, fill, action, number), root / relative, content, fill, action, number)


def validate(
    clips: Sequence[BottleClip], on_bad: OnBad = "error", duration_s: float = DURATION_S
) -> tuple[list[BottleClip], list[Problem]]:
    """Read every clip and fill in its rate and length.

    Missing clips are skipped with a warning; unreadable, multi-channel, short (under ``duration_s``),
    silent or clipped ones raise unless ``on_bad == "skip"``.

    Returns:
        The usable clips (filled copies), and the problems of the clips left out.

    Raises:
        mmnet.data.problems.DatasetError: naming every invalid clip, when ``on_bad == "error"``.
    """
    checked, problems = [], []
    for clip in clips:
        if not clip.path.is_file():
            problems.append(Problem(clip.id, clip.path, f"the clip {MANIFEST} lists", "missing"))
            continue
        try:
            samples, rate = read_clip(clip)
            _check_samples(clip.path, samples, rate, duration_s)
            checked.append(replace(clip, sample_rate=rate, n_samples=len(samples)))
        except InvalidFile as error:
            problems.append(Problem(clip.id, error.path, error.expected))
    return checked, triage(problems, on_bad)


def _check_samples(path: Path, samples: np.ndarray, rate: int, duration_s: float) -> None:
    need = int(round(duration_s * rate))
    if len(samples) < need:
        found = f"{len(samples) / rate:.3f} s"
        expected = f"a clip of at least {duration_s:g} s ({need} samples at {rate} Hz), found {found}"
        raise InvalidFile(path, expected + " (too short)")
    magnitude = np.abs(samples)
    if magnitude.max() <= SILENT_PEAK:
        silent = f"silent: every sample is within {SILENT_PEAK:g} of 0; was the microphone on?"
        raise InvalidFile(path, f"sound ({silent})")
    run, start = _longest_run(magnitude >= CLIP_LEVEL)
    if run >= CLIP_RUN:
        raise InvalidFile(
            path,
            f"samples below full scale (clipped: {run} consecutive samples at full scale from "
            f"{start / rate:.3f} s; lower the input gain)",
        )


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    """Length and first index of the longest run of True in ``mask`` ``[N]``; (0, 0) without any."""
    edges = np.flatnonzero(np.diff(np.concatenate([[False], mask, [False]]).astype(np.int8)))
    if edges.size == 0:
        return 0, 0
    starts, ends = edges[::2], edges[1::2]
    longest = int(np.argmax(ends - starts))
    return int(ends[longest] - starts[longest]), int(starts[longest])


def read_clip(clip: BottleClip) -> tuple[np.ndarray, int]:
    """Read one clip.

    Returns:
        ``samples`` ``[N]`` float32 (full scale 1), and the file's sample rate in Hz.

    Raises:
        InvalidFile: for a truncated or unreadable file, or one with other than one channel.
    """
    path = clip.path
    if (why := wav_truncation(path)) is not None:
        raise InvalidFile(path, why)
    try:
        samples, rate = soundfile.read(str(path), dtype="float32", always_2d=True)
    except (RuntimeError, soundfile.LibsndfileError) as error:
        raise InvalidFile(path, f"a readable WAVE file ({error})") from None
    if samples.shape[1] != 1:
        raise InvalidFile(path, f"a mono clip, found {samples.shape[1]} channels")
    if samples.shape[0] == 0:
        raise InvalidFile(path, "audio samples (the file has none)")
    return np.ascontiguousarray(samples[:, 0]), int(rate)
