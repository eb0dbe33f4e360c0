"""Reader of the sorting scenes layout (audio-visual robotic sorting, Secs. 6.3-6.4): images of the table
from above, the objects on it, and the instructions about them.

```
<root>/synth_settings.json           generator settings (the mark of a generated folder; absent for real data)
<root>/images/<scene>.png            the camera's colour image, RGB (the generator's: 640 x 480 PNG)
<root>/scenes/<scene>.json           {"scene", "image": "images/<scene>.png", "width", "height", "objects"}
<root>/instructions.jsonl            one instruction a line (`mmnet.data.scenes.instructions`)
```

- ``scenes/<scene>.json``: one JSON object per scene (`Scene.as_dict`). ``scene`` is its id, the file's
  name without ``.json``; ``image`` the image's path relative to the root (``/``-separated, inside it;
  any image OpenCV reads, PNG or JPEG, of any size); ``width`` and ``height`` the image's size in pixels;
  ``objects`` a list of ``{"id", "kind", "box", "color"}`` (bottles: ``{"id", "kind", "box", "content",
  "fill"}``): ``id`` an integer unique in the scene, ``kind`` in `KINDS`, ``box`` ``[x1, y1, x2, y2]``
  inside the image (`object_problem`), ``color`` in ``COLORS[kind]``, a bottle's ``content`` in
  `CONTENTS` and ``fill`` in ``FILLS_OF[content]``.
- ``instructions.jsonl``: `read_instructions` checks every line against the scenes.

`read_scenes` reads and checks every scene file (a missing image is an error too: the scene would be of
no use); `load_scenes` adds the instructions. A bad scene raises `DatasetError` naming its file and what
was expected there, unless ``on_bad="skip"``, which leaves the scene and its instructions out with a
warning. `read_image` decodes one scene's image.
"""

from __future__ import annotations

import json
from pathlib import Path, PurePosixPath

import cv2
import numpy as np

from mmnet.data.problems import InvalidFile, OnBad, Problem, triage
from mmnet.data.scenes.instructions import Instruction, read_instructions
from mmnet.data.scenes.scene import Scene, object_problem, scene_from_dict

SCENES_DIR = "scenes"
IMAGES_DIR = "images"
INSTRUCTIONS_FILE = "instructions.jsonl"
SCENE_KEYS = ("scene", "image", "width", "height", "objects")


def scene_file(scene_id: str) -> str:
    """A scene's JSON file, relative to the root."""
    return f"{SCENES_DIR}/{scene_id}.json"


def image_file(scene_id: str) -> str:
    """The generator's name for a scene's image, relative to the root."""
    return f"{IMAGES_DIR}/{scene_id}.png"


def read_scenes(root: Path | str, on_bad: OnBad = "error") -> tuple[list[Scene], list[Problem]]:
    """Read and check every ``<root>/scenes/*.json``.

    Returns:
        The valid scenes sorted by id, and the problems of the scenes left out (``on_bad="skip"``).

    Raises:
        FileNotFoundError: naming ``root`` when it is not a folder or has no ``scenes/`` folder.
        mmnet.data.problems.DatasetError: naming every invalid scene file (malformed JSON, a missing or
            mistyped key, an id other than the file's name, an image path outside the root or no image
            there, a bad or repeated object), when ``on_bad="error"``.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: not a folder; expected a scenes root with {SCENES_DIR}/")
    if not (root / SCENES_DIR).is_dir():
        raise FileNotFoundError(f"{root}: no {SCENES_DIR}/ folder; expected one JSON file per scene in it")
    scenes, problems = [], []
    for path in sorted((root / SCENES_DIR).glob("*.json")):
        try:
            scenes.append(_scene(root, path))
        except InvalidFile as error:
            problems.append(Problem(path.stem, error.path, error.expected))
    return scenes, triage(problems, on_bad)


def _scene(root: Path, path: Path) -> Scene:
    """One scene file, checked; InvalidFile saying what was expected."""
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InvalidFile(path, f"a UTF-8 JSON object ({error})") from None
    if not isinstance(record, dict):
        raise InvalidFile(path, f"a JSON object, found {type(record).__name__}")
    missing = [k for k in SCENE_KEYS if k not in record]
    if missing:
        raise InvalidFile(path, f"the keys {list(SCENE_KEYS)}, missing {missing}")
    if record["scene"] != path.stem:
        raise InvalidFile(path, f"scene {path.stem!r} (the file's name), found {record['scene']!r}")
    width, height = record["width"], record["height"]
    if not all(type(v) is int and v > 0 for v in (width, height)):
        raise InvalidFile(path, f"width and height positive integers (pixels), found {width!r}, {height!r}")
    image = record["image"]
    relative = PurePosixPath(image) if isinstance(image, str) else None
    if relative is None or not image or relative.is_absolute() or ".." in relative.parts:
        raise InvalidFile(path, f"an image path inside the root, found {image!r}")
    if not (root / relative).is_file():
        raise InvalidFile(root / relative, f"the image {scene_file(path.stem)} names; no file there")
    objects = record["objects"]
    if not (isinstance(objects, list) and all(isinstance(o, dict) for o in objects)):
        raise InvalidFile(path, f"objects: a list of JSON objects, found {objects!r}")
    seen = set()
    for n, o in enumerate(objects):
        object_id = o.get("id")
        if type(object_id) is not int or object_id in seen:
            expected = "an integer id unique in the scene"
            raise InvalidFile(path, f"{expected} for object {n} ({o.get('kind')}), found {object_id!r}")
        seen.add(object_id)
        if (why := object_problem(o, width, height)) is not None:
            raise InvalidFile(path, f"{why} (object {object_id})")
    return scene_from_dict(record)


def read_image(root: Path | str, scene: Scene) -> np.ndarray:
    """A scene's image, uint8 ``[height, width, 3]`` RGB.

    Raises:
        InvalidFile: naming the file when OpenCV cannot read it, or its size is not the scene's.
    """
    path = Path(root) / scene.image
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise InvalidFile(path, "an image OpenCV can read (PNG or JPEG)")
    height, width = image.shape[:2]
    if (width, height) != (scene.width, scene.height):
        expected = f"a {scene.width}x{scene.height} image, as {scene_file(scene.id)} says"
        raise InvalidFile(path, f"{expected}, found {width}x{height}")
    return np.ascontiguousarray(image[..., ::-1])


def load_scenes(
    root: Path | str, on_bad: OnBad = "error"
) -> tuple[list[Scene], list[Instruction], list[Problem]]:
    """`read_scenes`, then ``<root>/instructions.jsonl`` about them (`read_instructions`).

    Returns:
        The valid scenes sorted by id, their instructions in file order, and the problems of the scenes
        left out (``on_bad="skip"``), whose instructions are left out too.

    Raises:
        FileNotFoundError: as `read_scenes`, or when there is no instructions file.
        mmnet.data.problems.DatasetError: as `read_scenes`, or naming every bad line of the instructions.
    """
    root = Path(root)
    scenes, skipped = read_scenes(root, on_bad)
    by_id = {s.id: s for s in scenes}
    instructions = read_instructions(root / INSTRUCTIONS_FILE, by_id, skip={p.recording for p in skipped})
    return scenes, instructions, skipped
