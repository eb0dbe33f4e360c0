"""Synthetic medicine bottles (audio-visual robotic sorting, Sec. 6.2): writes `mmnet.data.bottles.layout`.

Visually identical plastic bottles hold one of 11 medicines at 1/4, 2/4 or 3/4 of their capacity, or
nothing; the robot turns each by four actions (yaw, roll, pitch, shake at 3.14 rad/s) and its arm's
microphone records 6 s per execution, 20 executions per action: 34 bottles x 4 actions x 20 = 2,720 clips,
16 kHz 16-bit mono, about 500 MB (100 s to generate on two busy cores). The physics is in `bottles_motion`
(the actions, the joints' noise) and `bottles_sound` (PhISEM contents, liquid, the bottle's modes, grip,
room and microphone; after shared/SYNTHESIS.md).

Each clip draws from its own seed (seed, content, fill, action, trial), so any subset of clips is
byte-identical to the same clips generated with the others. A clip is written into a hidden folder and
renamed into place when complete; ``manifest.csv`` lists the completed clips (rewritten every few seconds
and at the end), which a rerun skips; ``synth_settings.json`` records what the root was made with.

Calibration (``python -m mmnet.data.bottles.probe DIR`` on the default set, seed 0): MFCC mean and
standard deviation per clip, logistic regression, stratified 6-fold cross-validation (5:1 train/test per
class); accuracy in %, chance 8.3 (12 contents) and 2.9 (34 content x fill classes). The paper's GRU gets
61-75 on contents per action and 84 with all four, 34-51 on content x fill (Tables 2 and 3). The most
confused pairs are the look-alikes: hawthorn / red dates, pill / tablet, particle / semen cassiae, and
red dates / wax pill under shake.

| action | content | content x fill |
|---|---|---|
| yaw | 64.9 | 34.1 |
| roll | 73.8 | 42.2 |
| pitch | 76.6 | 38.5 |
| shake | 83.5 | 48.1 |
| all four | 90.6 | 53.5 |
"""

from __future__ import annotations

import csv
import io
import multiprocessing
import os
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import soundfile

from mmnet.data.bottles.layout import (
    ACTIONS,
    DURATION_S,
    MANIFEST,
    MANIFEST_HEADER,
    SAMPLE_RATE_HZ,
    clip_file,
    find_clips,
)
from mmnet.data.bottles.synth.sound import render_clip
from mmnet.data.generation import claim_folder, generation_lock, marked_with, run_jobs
from mmnet.data.medicines import CONTENTS, FILLS_OF
from mmnet.files import write_text

GENERATOR_VERSION = 1
SETTINGS_FILE = "synth_settings.json"
PARTIAL = ".partial"
MANIFEST_EVERY_S = 2.0
FILL_FRACTION = {"0": 0.0, "1/4": 0.25, "2/4": 0.5, "3/4": 0.75}


@dataclass(frozen=True)
class BottleSettings:
    """What a synthetic bottles dataset is made of; saved in its ``synth_settings.json``.

    Attributes:
        seed: the dataset's seed.
        trials: executions per bottle and action (numbered from 1).
        contents: a subset of `CONTENTS` (default all).
        actions: a subset of `ACTIONS` (default all).
    """

    seed: int = 0
    trials: int = 20
    contents: tuple[str, ...] = CONTENTS
    actions: tuple[str, ...] = ACTIONS

    def clips(self) -> list[tuple[str, str, str, int]]:
        """(content, fill, action, trial) of every clip, in `CONTENTS`, fill, `ACTIONS`, trial order."""
        if self.trials < 1:
            raise ValueError(f"trials must be >= 1, got {self.trials}")
        subsets = (("contents", self.contents, CONTENTS), ("actions", self.actions, ACTIONS))
        for name, chosen, known in subsets:
            if not chosen or not set(chosen) <= set(known):
                raise ValueError(f"{name} must be a non-empty subset of {known}, got {chosen}")
        return [
            (content, fill, action, trial)
            for content in CONTENTS
            if content in self.contents
            for fill in FILLS_OF[content]
            for action in ACTIONS
            if action in self.actions
            for trial in range(1, self.trials + 1)
        ]


def clip_rng(seed: int, content: str, fill: str, action: str, trial: int) -> np.random.Generator:
    """The clip's own random stream; no other clip's settings enter it."""
    fill_index = list(FILL_FRACTION).index(fill)
    return np.random.default_rng([seed, 3, CONTENTS.index(content), fill_index, ACTIONS.index(action), trial])


def write_clip(seed: int, content: str, fill: str, action: str, trial: int, path: Path) -> None:
    """Simulate one execution and write it to ``path`` (16 kHz, 16-bit PCM, mono)."""
    rng = clip_rng(seed, content, fill, action, trial)
    samples = render_clip(content, FILL_FRACTION[fill], action, DURATION_S, rng)
    soundfile.write(str(path), samples, SAMPLE_RATE_HZ, subtype="PCM_16")


@dataclass(frozen=True)
class _Job:
    root: str
    seed: int
    clip: tuple[str, str, str, int]


def _run_job(job: _Job) -> str:
    """Write one clip under a hidden name, then rename it into place; returns its file."""
    file = clip_file(*job.clip)
    root = Path(job.root)
    partial = root / PARTIAL / file.replace("/", "-")
    partial.parent.mkdir(parents=True, exist_ok=True)
    write_clip(job.seed, *job.clip, partial)
    target = root / file
    target.parent.mkdir(parents=True, exist_ok=True)
    os.replace(partial, target)
    return file


def _settings_json(settings: BottleSettings) -> dict:
    return {"generator": "bottles", "version": GENERATOR_VERSION, "settings": asdict(settings)}


def _write_manifest(root: Path, clips: list[tuple[str, str, str, int]], done: set[str]) -> None:
    table = io.StringIO()
    writer = csv.writer(table, lineterminator="\n")
    writer.writerow(MANIFEST_HEADER)
    writer.writerows([clip_file(*clip), *clip] for clip in clips if clip_file(*clip) in done)
    write_text(root / MANIFEST, table.getvalue())


def generated_files(root: Path | str, settings: BottleSettings) -> set[str]:
    """The clips already complete under ``root`` with these settings (their files, relative to it)."""
    root = Path(root)
    if not marked_with(root, SETTINGS_FILE, _settings_json(settings)) or not (root / MANIFEST).is_file():
        return set()
    return {str(c.path.relative_to(root)) for c in find_clips(root) if c.path.is_file()}


def generate(
    root: Path | str, settings: BottleSettings, workers: int | None = None, progress: bool = True
) -> list[str]:
    """Write the synthetic bottles dataset under ``root``, skipping clips already complete.

    Returns:
        The files (relative to ``root``) written now, sorted.

    Raises:
        ValueError: when ``root`` holds data generated with other settings, or for bad settings.
        DatasetError: when ``root`` holds files mmnet did not generate (`mmnet.data.generation.check_ours`).
    """
    root = Path(root)
    clips = settings.clips()
    claim_folder(root, SETTINGS_FILE, _settings_json(settings))
    with generation_lock(root):
        done = generated_files(root, settings)
        jobs = [_Job(str(root), settings.seed, clip) for clip in clips if clip_file(*clip) not in done]
        written, saved = [], time.monotonic()
        for file in run_jobs(
            _run_job,
            jobs,
            workers or min(multiprocessing.cpu_count(), 8),
            "bottle clips",
            progress,
            chunksize=4,
        ):
            done.add(file)
            written.append(file)
            if time.monotonic() - saved > MANIFEST_EVERY_S:
                _write_manifest(root, clips, done)
                saved = time.monotonic()
        _write_manifest(root, clips, done)
        shutil.rmtree(root / PARTIAL, ignore_errors=True)
    return sorted(written)
