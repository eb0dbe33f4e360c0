"""Synthetic sorting scenes (audio-visual robotic sorting, Secs. 6.3-6.4): writes `mmnet.data.scenes.layout`.

Each scene has two bowls of different colours in front (the bottom third of the image, one in each half),
`BOTTLE_COUNTS` visually identical medicine bottles, each with a content and fill drawn with replacement
(`CONTENTS`, ``FILLS_OF[content]``: two bottles may hold the same), and `FRUIT_COUNTS` fruits of random
kinds and colours (`FRUITS`, `COLORS`), placed at random without touching (`GAP_PX` apart, `BORDER_PX`
from the image's edge), drawn by `render` (the boxes are the tight boxes of the objects' pixels);
``instructions.jsonl`` holds every instruction of every scene (`scene_instructions`).

Measured on the default set (180 scenes, seed 0): 4,508 instructions, 25.0 a scene, 30% of them needing
sound (templates 1 and 4); 86 MB, 15 s to generate in one process on two busy cores, 9 s with two. The
paper has 180 scenes and 8,998 instructions, 50 a scene, of which 81% need sound: with at most 3 bottles
and 3 fruits, the rules of `scene_instructions` (each part refers to exactly one object, two place parts
each) give at most 32 a scene (every scene with 3 bottles and 3 fruits; 31% needing sound), 41 if the
fruits were of 3 distinct kinds, which would leave out template 5 (``the left apple`` needs two apples).
The counts lean toward 3 to come nearer.

Each scene draws from its own seed (seed, scene index), so any subset of scenes is byte-identical to the
same scenes generated with the others. A scene's image and then its JSON are written atomically; a scene
with both is complete, and a rerun skips it; ``synth_settings.json`` records what the root was made with
and is written first.
"""

from __future__ import annotations

import multiprocessing
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from mmnet.data.generation import claim_folder, generation_lock, run_jobs
from mmnet.data.medicines import CONTENTS, FILLS_OF
from mmnet.data.scenes.instructions import scene_instructions, write_instructions
from mmnet.data.scenes.layout import INSTRUCTIONS_FILE, image_file, scene_file
from mmnet.data.scenes.scene import COLORS, FRUITS, HEIGHT, WIDTH, Scene, SceneObject
from mmnet.data.scenes.synth.render import object_rng, object_shape, render
from mmnet.files import write_bytes, write_json

GENERATOR_VERSION = 1
SETTINGS_FILE = "synth_settings.json"
BOTTLE_COUNTS = (0.05, 0.1, 0.25, 0.6)
FRUIT_COUNTS = (0.05, 0.1, 0.25, 0.6)
"""The chance of 0, 1, 2 and 3 bottles (fruits) in a scene."""
BORDER_PX = 10
GAP_PX = 14
"""Each object's box is at least `BORDER_PX` inside the image and `GAP_PX` from any other's."""
BOWL_SHIFT_PX = 35
"""A bowl's centre is at most this far in x from the middle of its half of the image."""
TRIES = 200
"""Random positions tried per object before the scene's objects are drawn anew."""

Drawn = tuple[str, str | None, str | None, str | None]
"""An object drawn for a scene, before it is placed: (kind, colour, content, fill)."""
Box = tuple[float, float, float, float]


@dataclass(frozen=True)
class SceneSettings:
    """What a synthetic scenes dataset is made of; saved in its ``synth_settings.json``.

    Attributes:
        seed: the dataset's seed.
        scenes: how many scenes (``scene_0000``, ``scene_0001``, ...).
    """

    seed: int = 0
    scenes: int = 180

    def scene_ids(self) -> list[str]:
        """The ids of the scenes, in index order; ValueError for fewer than one scene."""
        if self.scenes < 1:
            raise ValueError(f"scenes must be >= 1, got {self.scenes}")
        return [scene_id(i) for i in range(self.scenes)]


def scene_id(index: int) -> str:
    """``7`` -> ``"scene_0007"``."""
    return f"scene_{index:04d}"


def draw_scene(seed: int, index: int) -> Scene:
    """Scene ``index`` of the dataset of ``seed``: its objects and their boxes (`render` draws it with the
    render seed ``(seed, index)``). Ids: the left bowl 0, the right bowl 1, then the bottles, the fruits."""
    rng = np.random.default_rng([seed, index, 3])  # render uses the streams (seed, index, 1) and (.., 2, id)
    while True:
        objects = _draw_objects(rng)
        boxes = _place(objects, (seed, index), rng)
        if boxes is not None:
            break
    placed = tuple(
        SceneObject(i, kind, box, color, content, fill)
        for i, ((kind, color, content, fill), box) in enumerate(zip(objects, boxes, strict=True))
    )
    return Scene(scene_id(index), image_file(scene_id(index)), WIDTH, HEIGHT, placed)


def _draw_objects(rng: np.random.Generator) -> list[Drawn]:
    """(kind, colour, content, fill) of each object: two bowls, then the bottles, then the fruits."""
    bowls = [("bowl", str(c), None, None) for c in rng.choice(COLORS["bowl"], 2, replace=False)]
    bottles = []
    for _ in range(rng.choice(4, p=BOTTLE_COUNTS)):
        content = str(rng.choice(CONTENTS))
        bottles.append(("bottle", None, content, str(rng.choice(FILLS_OF[content]))))
    fruits = []
    for _ in range(rng.choice(4, p=FRUIT_COUNTS)):
        kind = str(rng.choice(FRUITS))
        fruits.append((kind, str(rng.choice(COLORS[kind])), None, None))
    return bowls + bottles + fruits


def _place(objects: list[Drawn], seed: tuple[int, int], rng: np.random.Generator) -> list[Box] | None:
    """Boxes of the objects' sizes (`object_shape` on their streams), placed without touching: the bowls
    in the bottom third, then each other object where it fits; None when one fits nowhere."""
    boxes: list[Box] = []
    for i, (kind, color, _, _) in enumerate(objects):
        w, h = object_shape(kind, color, object_rng(seed, i)).size
        for _ in range(TRIES):
            if kind == "bowl":
                cx = WIDTH * (1 + 2 * i) / 4 + rng.uniform(-BOWL_SHIFT_PX, BOWL_SHIFT_PX)
                cy = rng.uniform(HEIGHT * 5 / 6 - 16, HEIGHT - BORDER_PX - h / 2)
                x1, y1 = round(cx - w / 2), round(cy - h / 2)
            else:
                x1 = int(rng.integers(BORDER_PX, WIDTH - BORDER_PX - w + 1))
                y1 = int(rng.integers(BORDER_PX, HEIGHT - BORDER_PX - h + 1))
            box = (float(x1), float(y1), float(x1 + w), float(y1 + h))
            if all(_apart(box, other) for other in boxes):
                boxes.append(box)
                break
        else:
            return None
    return boxes


def _apart(a: Box, b: Box) -> bool:
    """Whether boxes ``a`` and ``b`` are at least `GAP_PX` apart in x or in y."""
    return a[0] >= b[2] + GAP_PX or b[0] >= a[2] + GAP_PX or a[1] >= b[3] + GAP_PX or b[1] >= a[3] + GAP_PX


def write_scene(root: Path | str, seed: int, index: int) -> Scene:
    """Draw, render and write scene ``index``: its PNG, then its JSON, each atomically."""
    root = Path(root)
    scene = draw_scene(seed, index)
    image, _ = render(scene, (seed, index))
    ok, png = cv2.imencode(".png", np.ascontiguousarray(image[..., ::-1]))
    if not ok:
        raise RuntimeError(f"OpenCV could not encode {scene.image} as PNG")
    for folder in (root / scene.image).parent, (root / scene_file(scene.id)).parent:
        folder.mkdir(parents=True, exist_ok=True)
    write_bytes(root / scene.image, png.tobytes())
    write_json(root / scene_file(scene.id), scene.as_dict())
    return scene


@dataclass(frozen=True)
class _Job:
    root: str
    seed: int
    index: int


def _run_job(job: _Job) -> str:
    write_scene(job.root, job.seed, job.index)
    return scene_id(job.index)


def _settings_json(settings: SceneSettings) -> dict:
    return {"generator": "scenes", "version": GENERATOR_VERSION, "settings": asdict(settings)}


def _complete(root: Path, scene: str) -> bool:
    return (root / image_file(scene)).is_file() and (root / scene_file(scene)).is_file()


def generate(
    root: Path | str, settings: SceneSettings, workers: int | None = None, progress: bool = True
) -> list[str]:
    """Write the synthetic scenes dataset under ``root``, skipping scenes already complete.

    Returns:
        The files (relative to ``root``) written now, sorted: each new scene's image and JSON, and
        ``instructions.jsonl`` when any scene was new or it was missing.

    Raises:
        ValueError: when ``root`` holds data generated with other settings, or for bad settings.
        DatasetError: when ``root`` holds files mmnet did not generate (`mmnet.data.generation.check_ours`).
    """
    root = Path(root)
    ids = settings.scene_ids()
    claim_folder(root, SETTINGS_FILE, _settings_json(settings))
    with generation_lock(root):
        jobs = [_Job(str(root), settings.seed, i) for i, s in enumerate(ids) if not _complete(root, s)]
        workers = workers or min(multiprocessing.cpu_count(), 8)
        written = [
            file
            for scene in run_jobs(_run_job, jobs, workers, "scenes", progress, chunksize=4)
            for file in (image_file(scene), scene_file(scene))
        ]
        if written or not (root / INSTRUCTIONS_FILE).is_file():
            scenes = [draw_scene(settings.seed, i) for i in range(settings.scenes)]
            write_instructions(root / INSTRUCTIONS_FILE, [i for s in scenes for i in scene_instructions(s)])
            written.append(INSTRUCTIONS_FILE)
    return sorted(written)
