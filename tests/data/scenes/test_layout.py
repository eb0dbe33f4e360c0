"""The scenes reader (`mmnet.data.scenes.layout`): round trip, images, and every kind of bad scene file."""

from __future__ import annotations

import json
import logging
import shutil
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from mmnet.data.problems import DatasetError, InvalidFile
from mmnet.data.scenes.instructions import scene_instructions
from mmnet.data.scenes.layout import INSTRUCTIONS_FILE, load_scenes, read_image, read_scenes
from mmnet.data.scenes.synth.generate import draw_scene
from mmnet.data.scenes.synth.render import render

from .fixtures import TINY_SCENES

DAMAGED = "scene_0002"


@pytest.fixture
def root(scenes_root, tmp_path) -> Path:
    """A private copy of the tiny root, for tests that damage files."""
    copy = tmp_path / "root"
    shutil.copytree(scenes_root, copy)
    return copy


def _edit(root: Path, edit: Callable[[dict], None], scene: str = DAMAGED) -> Path:
    path = root / "scenes" / f"{scene}.json"
    record = json.loads(path.read_text())
    edit(record)
    path.write_text(json.dumps(record))
    return path


def test_round_trip(scenes_root):
    scenes, instructions, skipped = load_scenes(scenes_root)
    assert skipped == []
    assert scenes == [draw_scene(TINY_SCENES.seed, i) for i in range(TINY_SCENES.scenes)]
    assert instructions == [i for s in scenes for i in scene_instructions(s)]
    assert {i.scene for i in instructions} <= {s.id for s in scenes} and any(i.sound for i in instructions)
    image = read_image(scenes_root, scenes[5])
    assert image.shape == (480, 640, 3) and image.dtype == np.uint8 and image.flags.c_contiguous
    assert np.array_equal(image, render(scenes[5], (TINY_SCENES.seed, 5))[0])  # RGB, as drawn


def test_any_image_size_and_jpeg(root):
    scenes, _ = read_scenes(root)
    small = cv2.resize(read_image(root, scenes[1]), (320, 240), interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(root / "images" / "small.jpg"), small[..., ::-1])

    def to_jpeg(record: dict) -> None:
        record |= {"image": "images/small.jpg", "width": 320, "height": 240}
        for o in record["objects"]:
            o["box"] = [v / 2 for v in o["box"]]

    _edit(root, to_jpeg, scenes[1].id)
    scene = read_scenes(root)[0][1]
    assert (scene.width, scene.height, scene.image) == (320, 240, "images/small.jpg")
    image = read_image(root, scene)
    assert image.shape == (240, 320, 3) and np.abs(image.astype(int) - small).mean() < 4


def _set_box(record: dict) -> None:
    record["objects"][2]["box"] = [600.0, 400.0, 660.0, 450.0]


def _set_kind(record: dict) -> None:
    record["objects"][1]["kind"] = "plate"


def _drop_objects(record: dict) -> None:
    del record["objects"]


def _repeat_id(record: dict) -> None:
    record["objects"][1]["id"] = record["objects"][0]["id"]


def _bad_fill(record: dict) -> None:
    bottle = next(o for o in record["objects"] if o["kind"] == "bottle")
    bottle["fill"] = "0" if bottle["content"] != "empty" else "1/4"


def _rename(record: dict) -> None:
    record["scene"] = "scene_0099"


def _escape(record: dict) -> None:
    record["image"] = "../elsewhere.png"


BAD_RECORDS = {  # how to spoil a scene file, and what the error must say
    "box outside": (_set_box, r"a box inside the 640x480 image .* got \[600\.0, 400\.0, 660\.0, 450\.0\]"),
    "unknown kind": (_set_kind, r"an object kind in .*'bowl'.* got 'plate' \(object 1\)"),
    "missing key": (_drop_objects, r"the keys \[.*\], missing \['objects'\]"),
    "repeated id": (_repeat_id, r"an integer id unique in the scene for object 1 .*found 0"),
    "bad fill": (_bad_fill, r"a fill in \["),
    "other id": (_rename, r"scene 'scene_0002' \(the file's name\), found 'scene_0099'"),
    "image outside": (_escape, r"an image path inside the root, found '\.\./elsewhere\.png'"),
}


@pytest.mark.parametrize("damage", BAD_RECORDS)
def test_a_bad_scene_file_is_an_error_naming_it(root, damage):
    edit, message = BAD_RECORDS[damage]
    path = _edit(root, edit)
    with pytest.raises(DatasetError, match=message) as error:
        load_scenes(root)
    assert str(path) in str(error.value) and "on_bad=skip" in str(error.value)


@pytest.mark.parametrize("text", ['{"scene": "scene_0002", "objects": [', "[1, 2]", "\xff\xfe"])
def test_garbled_json_is_an_error_naming_the_file(root, text):
    path = root / "scenes" / f"{DAMAGED}.json"
    path.write_bytes(text.encode("latin-1"))
    with pytest.raises(DatasetError, match=r"a (UTF-8 )?JSON object") as error:
        read_scenes(root)
    assert str(path) in str(error.value)


def test_a_missing_image_is_an_error_naming_it(root):
    image = root / "images" / f"{DAMAGED}.png"
    image.unlink()
    message = rf"the image scenes/{DAMAGED}\.json names; no file there"
    with pytest.raises(DatasetError, match=message) as error:
        read_scenes(root)
    assert str(image) in str(error.value)


def test_on_bad_skip_leaves_the_scene_and_its_instructions_out(root, caplog):
    _edit(root, _set_kind)
    (root / "images" / "scene_0005.png").unlink()
    with caplog.at_level(logging.WARNING):
        scenes, instructions, skipped = load_scenes(root, on_bad="skip")
    assert [p.recording for p in skipped] == [DAMAGED, "scene_0005"]
    assert len(scenes) == 8 and {DAMAGED, "scene_0005"}.isdisjoint(s.id for s in scenes)
    assert instructions == [i for s in scenes for i in scene_instructions(s)]
    assert f"skipping {DAMAGED}" in caplog.text and "plate" in caplog.text


def test_bad_instructions_name_their_line_whatever_on_bad(root):
    path = root / INSTRUCTIONS_FILE
    lines = path.read_text().splitlines()
    assert json.loads(lines[3])["scene"] != DAMAGED
    lines[3] = lines[3].replace('"target": ', '"target": 99, "was": ', 1)
    path.write_text("\n".join(lines) + "\n")
    message = r"instructions\.jsonl: invalid; expected target: an object id .*found 99 on line 4"
    with pytest.raises(DatasetError, match=message):
        load_scenes(root)
    _edit(root, _set_kind)
    with pytest.raises(DatasetError, match=message):  # skipping a scene still checks the others' lines
        load_scenes(root, on_bad="skip")


def test_unreadable_or_resized_images(root):
    scenes, _ = read_scenes(root)
    path = root / scenes[0].image
    cv2.imwrite(str(path), np.zeros((240, 320, 3), np.uint8))
    with pytest.raises(InvalidFile, match=r"a 640x480 image, as scenes/scene_0000\.json says, found 320x240"):
        read_image(root, scenes[0])
    path.write_bytes(b"\x89PNG\r\n\x1a\n not really")
    with pytest.raises(InvalidFile, match="an image OpenCV can read") as error:
        read_image(root, scenes[0])
    assert error.value.path == path


def test_not_a_scenes_root(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a folder"):
        read_scenes(tmp_path / "nowhere")
    with pytest.raises(FileNotFoundError, match="no scenes/ folder"):
        load_scenes(tmp_path)
    (tmp_path / "scenes").mkdir()
    assert read_scenes(tmp_path) == ([], [])
    with pytest.raises(FileNotFoundError, match="instructions"):
        load_scenes(tmp_path)
