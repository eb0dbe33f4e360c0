"""The synthetic scenes generator and renderer: layout, determinism, resume, and pixels true to the boxes."""

from __future__ import annotations

import dataclasses
import itertools
import json
import shutil

import cv2
import numpy as np
import pytest

from mmnet.data.medicines import CONTENTS, FILLS_OF
from mmnet.data.problems import DatasetError
from mmnet.data.scenes.layout import INSTRUCTIONS_FILE, read_scenes
from mmnet.data.scenes.scene import COLORS, FRUITS, HEIGHT, WIDTH, Scene, SceneObject, object_problem
from mmnet.data.scenes.synth.generate import (
    BORDER_PX,
    GAP_PX,
    SETTINGS_FILE,
    SceneSettings,
    draw_scene,
    generate,
    write_scene,
)
from mmnet.data.scenes.synth.render import object_rng, object_shape, render
from mmnet.data.synth.__main__ import main as synth_main

from .fixtures import TINY_SCENES

CONTRAST = 30.0
"""The median of an object's pixels is at least this far (RGB distance, 0-255 each) from the mean colour of
the table around it (shadows included); 45 or more is measured."""


def _tight_box(labels: np.ndarray, object_id: int) -> tuple[float, float, float, float]:
    ys, xs = np.nonzero(labels == object_id)
    return float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1)


def _grid_scene(objects: list[tuple[str, str | None]], seed: tuple[int, int], columns: int) -> Scene:
    """The objects in a grid of ``columns`` x 2 cells, each centred in its cell."""
    cell_w, cell_h = WIDTH / columns, HEIGHT / 2
    placed = []
    for i, (kind, color) in enumerate(objects):
        w, h = object_shape(kind, color, object_rng(seed, i)).size
        x1, y1 = round((i % columns + 0.5) * cell_w - w / 2), round((i // columns + 0.5) * cell_h - h / 2)
        content, fill = ("pill", "2/4") if kind == "bottle" else (None, None)
        placed.append(SceneObject(i, kind, (x1, y1, x1 + w, y1 + h), color, content, fill))
    return Scene("grid", "images/grid.png", WIDTH, HEIGHT, tuple(placed))


def _check_pixels(scene: Scene, seed: tuple[int, int]) -> None:
    """Each object's box is the tight box of its label pixels, and it stands out from the table."""
    image, labels = render(scene, seed)
    assert image.shape == (scene.height, scene.width, 3) and image.dtype == np.uint8
    assert labels.dtype == np.int32 and set(np.unique(labels)) == {-1} | {o.id for o in scene.objects}
    for o in scene.objects:
        assert _tight_box(labels, o.id) == o.box, (o.kind, o.color)
        own = labels == o.id
        around = cv2.dilate(own.astype(np.uint8), np.ones((11, 11), np.uint8)).astype(bool) & (labels == -1)
        table = image[around].astype(np.float64).mean(0)
        distance = np.median(np.linalg.norm(image[own] - table, axis=1))
        assert distance > CONTRAST, (o.kind, o.color, distance)


def test_layout_and_formats(scenes_root):
    visible = {p.name for p in scenes_root.iterdir() if not p.name.startswith(".")}
    assert visible == {"images", "scenes", INSTRUCTIONS_FILE, SETTINGS_FILE}
    ids = [f"scene_{i:04d}" for i in range(10)]
    assert sorted(p.stem for p in (scenes_root / "scenes").iterdir()) == ids
    assert sorted(p.name for p in (scenes_root / "images").iterdir()) == [f"{i}.png" for i in ids]
    record = json.loads((scenes_root / "scenes" / "scene_0003.json").read_text())
    assert {k: record[k] for k in ("scene", "image", "width", "height")} == {
        "scene": "scene_0003",
        "image": "images/scene_0003.png",
        "width": 640,
        "height": 480,
    }
    png = cv2.imread(str(scenes_root / "images" / "scene_0003.png"), cv2.IMREAD_UNCHANGED)
    assert png.shape == (480, 640, 3) and png.dtype == np.uint8
    made = json.loads((scenes_root / SETTINGS_FILE).read_text())
    assert made == {"generator": "scenes", "version": 1, "settings": {"seed": 0, "scenes": 10}}
    lines = (scenes_root / INSTRUCTIONS_FILE).read_text().splitlines()
    assert len(lines) > 10 * 5 and json.loads(lines[0])["scene"] == "scene_0000"


def test_same_seed_same_bytes_and_a_subset_equals_the_whole(scenes_root, tmp_path, capsys):
    subset = tmp_path / "subset"
    assert synth_main(["scenes", "--out", str(subset), "--scenes", "3", "--quiet", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "3 scenes written" in out and "need sound" in out
    for i in range(3):
        for file in (f"images/scene_{i:04d}.png", f"scenes/scene_{i:04d}.json"):
            assert (subset / file).read_bytes() == (scenes_root / file).read_bytes(), file
    write_scene(tmp_path / "alone", 0, 7)
    for file in ("images/scene_0007.png", "scenes/scene_0007.json"):
        assert (tmp_path / "alone" / file).read_bytes() == (scenes_root / file).read_bytes()
    write_scene(tmp_path / "other_seed", 1, 7)
    png = "images/scene_0007.png"
    assert (tmp_path / "other_seed" / png).read_bytes() != (scenes_root / png).read_bytes()


def test_boxes_are_the_tight_boxes_of_the_rendered_pixels(scenes_root):
    scenes, _ = read_scenes(scenes_root)
    for i, scene in enumerate(scenes):
        image, _ = render(scene, (TINY_SCENES.seed, i))
        written = cv2.imread(str(scenes_root / scene.image))[..., ::-1]
        assert np.array_equal(image, written)  # the file holds exactly what render draws
        _check_pixels(scene, (TINY_SCENES.seed, i))


@pytest.mark.parametrize("seed", [(0, 1), (5, 2)])
def test_every_kind_and_colour_fills_its_box_and_stands_out(seed):
    bowls = [("bowl", c) for c in COLORS["bowl"]]
    others = [("bottle", None)] + [(kind, c) for kind in FRUITS for c in COLORS[kind]]
    _check_pixels(_grid_scene(bowls, seed, 3), seed)
    _check_pixels(_grid_scene(others, seed, 4), seed)


def test_bottles_look_the_same_whatever_they_hold(scenes_root):
    scenes, _ = read_scenes(scenes_root)
    scene = next(s for s in scenes if len(s.of_kind("bottle")) >= 2)
    seed = (TINY_SCENES.seed, int(scene.id.removeprefix("scene_")))
    refilled = []
    for n, o in enumerate(scene.objects):
        content = CONTENTS[(CONTENTS.index(o.content) + 1 + n) % len(CONTENTS)] if o.content else None
        fill = FILLS_OF[content][-1] if content else None
        refilled.append(dataclasses.replace(o, content=content, fill=fill))
    assert refilled != list(scene.objects)
    other = dataclasses.replace(scene, objects=tuple(refilled))
    for a, b in zip(render(scene, seed), render(other, seed), strict=True):
        assert np.array_equal(a, b)
    shapes = [object_shape("bottle", None, np.random.default_rng(n)) for n in range(3)]
    assert shapes[0] == shapes[1] == shapes[2] and shapes[0].size == (49, 49)
    assert {(o.box[2] - o.box[0], o.box[3] - o.box[1]) for s in scenes for o in s.of_kind("bottle")} == {
        (49.0, 49.0)
    }


def test_placement_bowls_counts_and_contents():
    scenes = [draw_scene(0, i) for i in range(300)]
    counts = {"bottle": set(), "fruit": set()}
    for scene in scenes:
        bowls = scene.of_kind("bowl")
        assert [b.id for b in bowls] == [0, 1] and bowls[0].color != bowls[1].color
        assert bowls[0].center[0] < WIDTH / 2 < bowls[1].center[0]
        assert all(b.center[1] > HEIGHT * 2 / 3 for b in bowls)
        counts["bottle"].add(len(scene.of_kind("bottle")))
        counts["fruit"].add(sum(o.kind in FRUITS for o in scene.objects))
        for o in scene.objects:
            assert object_problem(o.as_dict(), WIDTH, HEIGHT) is None
            x1, y1, x2, y2 = o.box
            assert min(x1, y1) >= BORDER_PX and x2 <= WIDTH - BORDER_PX and y2 <= HEIGHT - BORDER_PX
        for a, b in itertools.combinations(scene.objects, 2):  # no two boxes closer than GAP_PX
            (ax1, ay1, ax2, ay2), (bx1, by1, bx2, by2) = a.box, b.box
            assert max(ax1 - bx2, bx1 - ax2, ay1 - by2, by1 - ay2) >= GAP_PX, (scene.id, a.id, b.id)
    assert counts == {"bottle": {0, 1, 2, 3}, "fruit": {0, 1, 2, 3}}
    bottles = [o for s in scenes for o in s.of_kind("bottle")]
    assert {o.content for o in bottles} == set(CONTENTS)
    assert any(len({o.content for o in s.of_kind("bottle")}) < len(s.of_kind("bottle")) for s in scenes)


def test_rerun_skips_complete_scenes_and_refuses_other_settings(scenes_root, tmp_path):
    root = tmp_path / "copy"
    shutil.copytree(scenes_root, root)
    assert generate(root, TINY_SCENES, progress=False) == []
    lost = root / "images" / "scene_0004.png"
    before, instructions = lost.read_bytes(), (root / INSTRUCTIONS_FILE).read_bytes()
    lost.unlink()
    written = generate(root, TINY_SCENES, workers=1, progress=False)
    assert written == ["images/scene_0004.png", INSTRUCTIONS_FILE, "scenes/scene_0004.json"]
    assert lost.read_bytes() == before and (root / INSTRUCTIONS_FILE).read_bytes() == instructions
    with pytest.raises(ValueError, match="other settings"):
        generate(root, SceneSettings(seed=3, scenes=10), progress=False)
    foreign = tmp_path / "real"
    (foreign / "scenes").mkdir(parents=True)
    with pytest.raises(DatasetError, match="did not generate"):
        generate(foreign, TINY_SCENES, progress=False)
    with pytest.raises(ValueError, match=">= 1"):
        generate(tmp_path / "none", SceneSettings(scenes=0), progress=False)
    assert synth_main(["scenes", "--out", str(foreign), "--quiet"]) == 2
