"""Synthetic 'making cereal' (Pieropan et al. 2014): writes the layout of `mmnet.data.cereal.layout`.

Each recording is scripted once (`cereal_script.perform`, in its subject's `Style`) and rendered into the
streams the real set records: 30 Hz object poses with timestamp jitter, dropped frames and tracking noise
(`poses.tsv`), the Kinect array's 4 channels at 16 kHz, 32-bit (`audio.wav`) on an audio clock that
starts up to 0.3 s before or after the video and drifts a few ppm, revealed by per-block timestamps
(`audio_timestamps.tsv`), and the annotators' segments, a little off the sounds (`labels.ass`).

Every recording draws from its own seed (seed, subject, recording), its subject's style from (seed,
subject) and its objects from (seed, role, instance), so any subset of recordings is byte-identical to
the same recordings generated with the others. A recording is written into a hidden folder and renamed
into place when complete; the manifest lists the completed ones, which a rerun skips.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import soundfile
from scipy.spatial.transform import Rotation

from mmnet.data.cereal.labels import AUDIO_TIMES_HEADER, POSES_HEADER
from mmnet.data.cereal.layout import (
    AUDIO_FILE,
    AUDIO_TIMES_FILE,
    LABELS_FILE,
    POSES_FILE,
    ROLES,
    VIDEO_RATE_HZ,
)
from mmnet.data.cereal.synth.events import RATE_HZ
from mmnet.data.cereal.synth.scene import INSTANCES, Camera, draw_camera, scene_object, subject_style
from mmnet.data.cereal.synth.script import Performance, perform
from mmnet.data.cereal.synth.sound import array_audio
from mmnet.data.generation import check_ours, generation_lock, run_jobs
from mmnet.files import write_json

GENERATOR_VERSION = 1
MANIFEST = "synth_manifest.json"
PARTIAL = ".partial"
EPOCH_S = 1_380_000_000.0  # September 2013, about when the real set was recorded
AUDIO_BLOCK = 512
LABEL_TEXT = {  # as the paper writes them; the reader matches case-insensitively
    "open milk box": "Open Milk Box",
    "pour milk": "Pour Milk",
    "close milk box": "Close Milk Box",
    "open cereal box": "Open Cereal Box",
    "pour cereals": "Pour Cereals",
    "close cereal box": "Close Cereal Box",
}
ASS_HEADER = """[Script Info]
; Labels of one recording of 'making cereal' (mmnet synthetic)
Title: {title}
ScriptType: v4.00+
WrapStyle: 0
PlayResX: 640
PlayResY: 480
ScaledBorderAndShadow: yes

[V4+ Styles]
Format: Name, Fontname, Fontsize, PrimaryColour, SecondaryColour, OutlineColour, BackColour, Bold, \
Italic, Underline, StrikeOut, ScaleX, ScaleY, Spacing, Angle, BorderStyle, Outline, Shadow, Alignment, \
MarginL, MarginR, MarginV, Encoding
Style: Default,Arial,20,&H00FFFFFF,&H000000FF,&H00000000,&H00000000,0,0,0,0,100,100,0,0,1,2,2,2,10,10,10,1

[Events]
Format: Layer, Start, End, Style, Name, MarginL, MarginR, MarginV, Effect, Text
"""


@dataclass(frozen=True)
class CerealSettings:
    """What a synthetic cereal dataset is made of; saved in its manifest."""

    seed: int = 0
    subjects: int = 8
    recordings_per_subject: int = 6

    def recording_ids(self) -> list[tuple[int, int]]:
        """(subject, recording) numbers, each from 1."""
        if self.subjects < 1 or self.recordings_per_subject < 1:
            raise ValueError(f"subjects and recordings_per_subject must be >= 1, got {self}")
        return [
            (s, r) for s in range(1, self.subjects + 1) for r in range(1, self.recordings_per_subject + 1)
        ]


def recording_id(subject: int, recording: int) -> str:
    return f"s{subject:02d}/r{recording:02d}"


def _ass_time(seconds: float) -> str:
    centis = int(round(max(seconds, 0.0) * 100))
    return f"{centis // 360000}:{centis // 6000 % 60:02d}:{centis // 100 % 60:02d}.{centis % 100:02d}"


def _labels(perf: Performance, video_start_s: float, title: str, rng: np.random.Generator) -> str:
    """The annotator's .ass: boundaries a little early at the start, late at the end, and noisy."""
    lines = []
    for label, start, end in sorted(perf.segments, key=lambda s: s[1]):
        start = max(start + rng.normal(-0.05, 0.12) - video_start_s, 0.0)
        end = max(end + rng.normal(0.05, 0.12) - video_start_s, start + 0.2)
        lines.append(f"Dialogue: 0,{_ass_time(start)},{_ass_time(end)},Default,,0,0,0,,{LABEL_TEXT[label]}")
    return ASS_HEADER.format(title=title) + "\n".join(lines) + "\n"


def _tracked(perf: Performance, role: str, camera: Camera, frame_s: np.ndarray, rng: np.random.Generator):
    """What the tracker reports for one object at ``frame_s`` ``[F]``: camera-frame positions ``[F, 3]``,
    quaternions ``[F, 4]`` (w, x, y, z; w >= 0) and which frames it reports ``[F]``.

    Held objects are partly hidden by the hand: noisier, now and then missing, and sometimes lost for up to
    a second (the last estimate is repeated until pose detection recovers it).
    """
    track = perf.tracks[role]
    position, rotation = track.sample(frame_s)
    position, rotation = camera.to_camera(position), Rotation.from_matrix(camera.rotation.T) * rotation
    held = np.zeros(len(frame_s), bool)
    for start, end in track.held:
        inside = np.flatnonzero((frame_s >= start) & (frame_s <= end))
        held[inside] = True
        if inside.size > 10 and rng.random() < 0.3:
            lost = int(rng.integers(inside[0], inside[-1] - 5))
            frozen = np.arange(lost, min(lost + int(rng.uniform(0.2, 1.0) * VIDEO_RATE_HZ), inside[-1]))
            position[frozen] = position[lost]
            rotation = _frozen(rotation, frozen, lost)
    noise = (1.0 + held)[:, None]
    position = position + rng.normal(0, 1, (len(frame_s), 3)) * [1.5e-3, 1.5e-3, 3e-3] * noise
    jitter = Rotation.from_rotvec(rng.normal(0, np.radians(0.6), (len(frame_s), 3)) * noise)
    xyzw = (jitter * rotation).as_quat()
    wxyz = np.roll(xyzw, 1, axis=1) * np.where(xyzw[:, 3:] < 0, -1.0, 1.0)
    seen = ~held | (rng.random(len(frame_s)) > 0.01)
    seen[[0, -1]] = True
    return position, wxyz, seen


def _frozen(rotation: Rotation, frames: np.ndarray, source: int) -> Rotation:
    quat = rotation.as_quat()
    quat[frames] = quat[source]
    return Rotation.from_quat(quat)


def _poses(perf: Performance, camera: Camera, frame_s: np.ndarray, clock_s: float, rng) -> str:
    """``poses.tsv``: one line per object per frame, objects in name order."""
    tracked = [(perf.objects[role].name, *_tracked(perf, role, camera, frame_s, rng)) for role in ROLES]
    tracked.sort(key=lambda t: t[0])
    lines = ["\t".join(POSES_HEADER)]
    for k, time_s in enumerate(frame_s):
        for name, position, wxyz, seen in tracked:
            if seen[k]:
                values = [f"{v:.5f}" for v in position[k]] + [f"{v:.6f}" for v in wxyz[k]]
                lines.append(f"{clock_s + time_s:.6f}\t{name}\t" + "\t".join(values))
    return "\n".join(lines) + "\n"


def write_recording(seed: int, subject: int, recording: int, folder: Path) -> dict[str, float]:
    """Simulate one recording and write its four files into ``folder``.

    Returns:
        The generator's truth: ``audio_offset_s`` (first audio sample minus first video frame, recording
        clock) and ``duration_s`` (the script's length).
    """
    rng = np.random.default_rng([seed, 1, subject, recording])
    objects = {role: scene_object(seed, role, int(rng.integers(1, INSTANCES[role] + 1))) for role in ROLES}
    perf = perform(subject_style(seed, subject), objects, rng)
    camera = draw_camera(rng)
    clock_s = EPOCH_S + 86400.0 * subject + 900.0 * recording + float(rng.uniform(0, 300))
    n_frames = int(perf.duration_s * VIDEO_RATE_HZ) + 1
    frame_s = np.arange(n_frames) / VIDEO_RATE_HZ + rng.normal(0, 1.5e-3, n_frames)
    kept = rng.random(n_frames) > 0.004  # dropped frames
    kept[[0, -1]] = True
    frame_s = frame_s[kept]

    signs = rng.choice([-1.0, 1.0], 2)
    audio_start = signs[0] * rng.uniform(0.05, 0.3)
    audio_end = perf.duration_s + signs[1] * rng.uniform(0.05, 0.3)
    true_rate = RATE_HZ * (1.0 + rng.normal(0.0, 3e-5))  # the audio clock drifts against the host's
    n_samples = int((audio_end - audio_start) * true_rate)
    t_audio = audio_start + np.arange(n_samples) / true_rate
    audio = array_audio(perf, camera, t_audio, rng)
    first = np.arange(0, n_samples, AUDIO_BLOCK)
    block_s = clock_s + t_audio[first] + rng.normal(0.0, 3e-4, len(first))  # host timestamps jitter

    folder.mkdir(parents=True)
    soundfile.write(str(folder / AUDIO_FILE), audio, RATE_HZ, subtype="PCM_32")
    blocks = [f"{i}\t{t:.6f}" for i, t in zip(first.tolist(), block_s.tolist(), strict=True)]
    (folder / AUDIO_TIMES_FILE).write_text("\t".join(AUDIO_TIMES_HEADER) + "\n" + "\n".join(blocks) + "\n")
    (folder / POSES_FILE).write_text(_poses(perf, camera, frame_s, clock_s, rng))
    title = recording_id(subject, recording)
    (folder / LABELS_FILE).write_text(_labels(perf, frame_s[0], title, rng))
    return {"audio_offset_s": float(audio_start - frame_s[0]), "duration_s": float(perf.duration_s)}


@dataclass(frozen=True)
class _Job:
    root: str
    seed: int
    subject: int
    recording: int


def _run_job(job: _Job) -> tuple[str, dict[str, float]]:
    """Write one recording in a hidden folder, then rename it into place."""
    rec_id = recording_id(job.subject, job.recording)
    root = Path(job.root)
    partial = root / PARTIAL / rec_id.replace("/", "-")
    shutil.rmtree(partial, ignore_errors=True)
    truth = write_recording(job.seed, job.subject, job.recording, partial)
    target = root / rec_id
    shutil.rmtree(target, ignore_errors=True)  # left by an older or interrupted generation
    target.parent.mkdir(parents=True, exist_ok=True)
    os.replace(partial, target)
    return rec_id, truth


def _read_manifest(root: Path) -> dict | None:
    path = root / MANIFEST
    return json.loads(path.read_text()) if path.is_file() else None


def _write_manifest(root: Path, settings: CerealSettings, done: dict[str, dict]) -> None:
    manifest = {
        "generator": "cereal",
        "version": GENERATOR_VERSION,
        "settings": asdict(settings),
        "recordings": dict(sorted(done.items())),
    }
    write_json(root / MANIFEST, manifest)


def _made_with(manifest: dict, settings: CerealSettings) -> bool:
    return (manifest.get("generator"), manifest.get("version"), manifest.get("settings")) == (
        "cereal",
        GENERATOR_VERSION,
        asdict(settings),
    )


def generated_recordings(root: Path | str, settings: CerealSettings) -> dict[str, dict]:
    """Recordings already complete under ``root`` with these settings, with their generator truth."""
    root = Path(root)
    manifest = _read_manifest(root)
    if manifest is None or not _made_with(manifest, settings):
        return {}
    return {rec_id: truth for rec_id, truth in manifest["recordings"].items() if (root / rec_id).is_dir()}


def generate(
    root: Path | str, settings: CerealSettings, workers: int | None = None, progress: bool = True
) -> list[str]:
    """Write the synthetic cereal dataset under ``root``, skipping recordings already complete.

    Returns:
        The ids of the recordings written now.

    Raises:
        ValueError: when ``root`` holds data generated with other settings.
        DatasetError: when ``root`` holds files mmnet did not generate (`mmnet.data.generation.check_ours`).
    """
    root = Path(root)
    check_ours(root, MANIFEST)
    manifest = _read_manifest(root)
    empty = manifest is not None and manifest.get("generator") == "cereal" and not manifest.get("recordings")
    if manifest is not None and not empty and not _made_with(manifest, settings):
        raise ValueError(
            f"{root} holds synthetic data made with other settings ({manifest.get('generator')} "
            f"{manifest.get('settings')}); choose another --out or delete it"
        )
    root.mkdir(parents=True, exist_ok=True)
    if manifest is None:  # the mark of a folder mmnet generates into, before any recording
        _write_manifest(root, settings, {})
    with generation_lock(root):
        done = generated_recordings(root, settings)
        jobs = [
            _Job(str(root), settings.seed, s, r)
            for s, r in settings.recording_ids()
            if recording_id(s, r) not in done
        ]
        written = []
        for rec_id, truth in run_jobs(
            _run_job, jobs, workers or min(multiprocessing.cpu_count(), 8), "cereal recordings", progress
        ):
            done[rec_id] = truth
            written.append(rec_id)
            _write_manifest(root, settings, done)
        shutil.rmtree(root / PARTIAL, ignore_errors=True)
    return sorted(written)
