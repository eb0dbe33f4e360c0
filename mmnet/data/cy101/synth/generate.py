"""Synthetic CY101: writes the raw CY101 layout (see `mmnet.data.cy101.layout`) from simulated physics.

Each recording is simulated once (`motion.simulate`) and rendered into the three streams it records:
JPEG frames (`render`), a stereo 44.1 kHz wav (`sound`) and 500 Hz joint torques with the end-effector
position (`torque`). Every recording draws from its own seed (seed, object, behavior, execution), so a
behavior generated alone is identical to the same behavior generated with the others.
"""

from __future__ import annotations

import json
import multiprocessing
import shutil
import time
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path

import cv2
import numpy as np
import soundfile

from mmnet.data.cy101.behaviors import BEHAVIORS, VIDEO_RATE_HZ, Behavior, behavior
from mmnet.data.cy101.synth.motion import simulate
from mmnet.data.cy101.synth.objects import PROTOTYPES, ObjectProps, draw_object
from mmnet.data.cy101.synth.render import behavior_frames
from mmnet.data.cy101.synth.sound import AUDIO_RATE_HZ, behavior_audio
from mmnet.data.cy101.synth.torque import behavior_torques
from mmnet.data.generation import check_ours, generation_lock, run_jobs
from mmnet.files import write_json

GENERATOR_VERSION = 1
MANIFEST = "synth_manifest.json"
VISION_PARTS = 4
EPOCH_S = 1_382_000_000  # October 2013, when CY101 was recorded
JPEG_QUALITY = 90


def cy101_object_names() -> list[str]:
    """The 100 real CY101 object names, sorted."""
    text = resources.files("mmnet.data.cy101.synth").joinpath("cy101_objects.txt").read_text()
    return sorted(line.strip() for line in text.splitlines() if line.strip())


@dataclass(frozen=True)
class ExploreSettings:
    """What a synthetic exploration dataset is made of; saved in its manifest."""

    seed: int = 0
    objects_per_category: int = 5
    trials: int = 5
    categories: tuple[str, ...] = tuple(sorted(PROTOTYPES))

    def objects(self) -> list[str]:
        """Real CY101 names first; a category asked for more objects than CY101 has gets numbered ones."""
        real = cy101_object_names()
        names = []
        for category in self.categories:
            if category not in PROTOTYPES:
                raise ValueError(f"unknown category {category!r}; expected one of {sorted(PROTOTYPES)}")
            own = [n for n in real if n.partition("_")[0] == category]
            extra = [f"{category}_synthetic{i}" for i in range(len(own), self.objects_per_category)]
            names += (own + extra)[: self.objects_per_category]
        return sorted(names)


@dataclass(frozen=True)
class _Job:
    root: str
    settings: ExploreSettings
    object_name: str
    object_index: int
    folder: str
    execution: int
    vision_part: int


def _object_props(settings: ExploreSettings, name: str, index: int) -> ObjectProps | None:
    if name == "no_object":
        return None
    return draw_object(name, np.random.default_rng([settings.seed, index]))


def _vision_parts(folders: list[str]) -> dict[str, int]:
    """Object folders are spread alphabetically over the vision_data_part{1..4} folders."""
    ranked = sorted(folders)
    return {name: 1 + rank * VISION_PARTS // len(ranked) for rank, name in enumerate(ranked)}


def write_recording(job: _Job) -> str:
    """Simulate and write one recording; returns its id."""
    b = behavior(job.folder)
    behavior_index = list(BEHAVIORS).index(b.name)
    rng = np.random.default_rng([job.settings.seed, job.object_index, behavior_index, job.execution])
    props = _object_props(job.settings, job.object_name, job.object_index)
    n_frames = b.typical_frames + (int(rng.integers(-2, 3)) if b.typical_frames > 5 else 0)
    duration_s = n_frames / VIDEO_RATE_HZ
    motion = simulate(job.folder, props, duration_s, rng)
    start_ns = (EPOCH_S + 3600 * job.object_index + 300 * behavior_index + 30 * job.execution) * 10**9
    rel = Path(job.object_name) / "trial_1" / f"exec_{job.execution}" / job.folder
    root = Path(job.root)

    vision_dir = root / f"vision_data_part{job.vision_part}" / rel
    vision_dir.mkdir(parents=True, exist_ok=True)
    frame_times = (np.arange(n_frames) + 0.5) / VIDEO_RATE_HZ
    for time_s, frame in zip(frame_times, behavior_frames(motion, props, frame_times, rng), strict=True):
        ok, jpeg = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        (vision_dir / f"{start_ns + int(time_s * 1e9)}.jpg").write_bytes(jpeg.tobytes())
    if "audio" not in b.modalities:
        return f"{rel}"

    rc_dir = root / "rc_data" / rel
    (rc_dir / "hearing").mkdir(parents=True, exist_ok=True)
    (rc_dir / "proprioception").mkdir(parents=True, exist_ok=True)
    offset_s = float(rng.uniform(0.05, 0.25))
    audio_s = duration_s + offset_s + float(rng.uniform(0.0, 0.2))
    mono = behavior_audio(
        motion,
        props,
        audio_s,
        offset_s,
        motor_level=float(rng.uniform(0.002, 0.004)),
        room_level=float(rng.uniform(0.001, 0.003)),
        rng=rng,
    )
    delay = int(rng.integers(3, 12))  # the second microphone hears it a little later and quieter
    right = 0.8 * np.concatenate([np.zeros(delay, np.float32), mono[:-delay]])
    right += rng.normal(0.0, 0.0005, len(mono)).astype(np.float32)
    stereo = np.clip(np.stack([mono, right], axis=1), -1.0, 1.0)
    audio_start_ns = start_ns - int(offset_s * 1e9)
    soundfile.write(
        str(rc_dir / "hearing" / f"{audio_start_ns}.wav"), stereo, AUDIO_RATE_HZ, subtype="PCM_16"
    )

    torques = behavior_torques(motion, props.mass_kg if props else 0.0, rng)
    jitter_ns = rng.normal(0.0, 50e3, len(motion.t))
    stamps = start_ns + np.round(motion.t * 1e9 + jitter_ns).astype(np.int64)
    stamps = np.maximum.accumulate(stamps)
    _write_table(rc_dir / "proprioception" / "ttrq0.txt", stamps, torques)
    # end effector in the robot's base frame: the table frame shifted to where the robot stands
    position = np.column_stack(
        [0.55 + motion.gripper[:, 0], np.full(len(stamps), 0.2), motion.gripper[:, 1] - 0.05]
    )
    _write_table(rc_dir / "proprioception" / "cpos0.txt", stamps, position)
    return f"{rel}"


def _write_table(path: Path, stamps: np.ndarray, values: np.ndarray) -> None:
    """Write CY101's tab-separated table: a line per sample, its ns time stamp then ``values`` ``[n, k]``
    to 5 decimals. One format string per line (5x faster than formatting each number with ``np.char``)."""
    line = "%d" + "\t%.5f" * values.shape[1] + "\n"
    rows = zip(stamps.tolist(), values.astype(np.float64).tolist(), strict=True)
    path.write_text("".join([line % (stamp, *row) for stamp, row in rows]))


def _read_manifest(root: Path) -> dict | None:
    path = root / MANIFEST
    return json.loads(path.read_text()) if path.is_file() else None


def _write_manifest(root: Path, settings: ExploreSettings, done: list[str]) -> None:
    manifest = {
        "generator": "explore",
        "version": GENERATOR_VERSION,
        "settings": asdict(settings),
        "behaviors": sorted(done),
    }
    write_json(root / MANIFEST, manifest)


def generated_behaviors(root: Path, settings: ExploreSettings) -> set[str]:
    """Behaviors (paper names) already generated completely under ``root`` with these settings."""
    manifest = _read_manifest(Path(root))
    if manifest is None:
        return set()
    same = manifest.get("version") == GENERATOR_VERSION and manifest.get("settings") == json.loads(
        json.dumps(asdict(settings))
    )
    return set(manifest["behaviors"]) if same else set()


def _clear_behavior(root: Path, folder: str) -> None:
    """Remove a behavior's folders left by an interrupted or older generation."""
    for top in [root / "rc_data", *sorted(root.glob("vision_data_part*"))]:
        for path in top.glob(f"*/trial_*/exec_*/{folder}"):
            shutil.rmtree(path)


def generate(
    root: Path | str,
    settings: ExploreSettings,
    behaviors: list[Behavior] | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> dict[str, float]:
    """Write the synthetic exploration dataset under ``root`` (skipping behaviors already complete).

    Raises:
        ValueError: when ``root`` holds data generated with other settings.
        DatasetError: when ``root`` holds files mmnet did not generate (`mmnet.data.generation.check_ours`).

    Returns:
        Seconds taken per generated behavior.
    """
    root = Path(root)
    behaviors = list(BEHAVIORS.values()) if behaviors is None else behaviors
    check_ours(root, MANIFEST)
    manifest = _read_manifest(root)
    if manifest is not None and not generated_behaviors(root, settings) and manifest["behaviors"]:
        raise ValueError(
            f"{root} holds synthetic data made with other settings ({manifest['settings']}); "
            "choose another --out or delete it"
        )
    root.mkdir(parents=True, exist_ok=True)
    if manifest is None:  # the mark of a folder mmnet generates into, before any recording
        _write_manifest(root, settings, [])
    objects = ["no_object", *settings.objects()]
    parts = _vision_parts(objects)
    timings = {}
    workers = workers or min(multiprocessing.cpu_count(), 8)
    for b in behaviors:
        with generation_lock(root):
            if b.name in generated_behaviors(root, settings):
                continue
            timings[b.name] = _generate_behavior(root, settings, b, objects, parts, workers, progress)
    return timings


def _generate_behavior(root, settings, b, objects, parts, workers, progress) -> float:
    """Write one behavior's recordings and record it in the manifest; returns the seconds taken."""
    _clear_behavior(root, b.folder)
    jobs = [
        _Job(str(root), settings, name, i, b.folder, k, parts[name])
        for i, name in enumerate(objects)
        for k in range(1, settings.trials + 1)
    ]
    started = time.perf_counter()
    for _ in run_jobs(write_recording, jobs, workers, f"{b.name} ({b.folder})", progress, chunksize=4):
        pass
    _write_manifest(root, settings, sorted(generated_behaviors(root, settings) | {b.name}))
    return time.perf_counter() - started
