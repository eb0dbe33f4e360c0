"""Sorting-scene instructions (`mmnet.data.scenes.instructions`): the paper's templates, unique referents,
round trips, and every kind of bad line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mmnet.data.medicines import CONTENTS, EMPTY, EMPTY_FILL, FILLS_OF
from mmnet.data.problems import DatasetError
from mmnet.data.scenes.instructions import (
    KEYS,
    MARGIN_PX,
    NEXT_MAX_PX,
    NEXT_RATIO,
    SOUND_TEMPLATES,
    TEMPLATES,
    VOCABULARY,
    WEIGHT_WORDS,
    Instruction,
    parse,
    read_instructions,
    resolve,
    scene_instructions,
    tokenize,
    write_instructions,
)
from mmnet.data.scenes.scene import COLORS, FRUITS, Scene, SceneObject

PAPER_TEMPLATES = (
    "Place the bottle with <content> in the <location> bowl.",
    "Place the <location> bottle in the <location> bowl.",
    "Place the bottle <relation> in the <location> bowl.",
    "Place the bottle with <weight><content> in the <location> bowl.",
    "Place the <location><object> in the <location> bowl.",
    "Place the <obj>-<relation> in the <color> bowl.",
    "Place the <color><object> in the <location> bowl.",
)


def _box(x: float, y: float, w: float = 40, h: float = 40) -> tuple[float, float, float, float]:
    """A ``w`` x ``h`` box centred on ``(x, y)``."""
    return (x - w / 2, y - h / 2, x + w / 2, y + h / 2)


def _bowls(left_x: float = 120, right_x: float = 520) -> list[SceneObject]:
    """Object 0 a blue bowl, object 1 a red one, at the bottom of the image."""
    return [
        SceneObject(0, "bowl", _box(left_x, 420, 100, 80), color="blue"),
        SceneObject(1, "bowl", _box(right_x, 420, 100, 80), color="red"),
    ]


def _bottle(id: int, x: float, y: float = 150, content: str = "pill", fill: str = "2/4") -> SceneObject:
    return SceneObject(id, "bottle", _box(x, y), content=content, fill=fill)


def _scene(*objects: SceneObject, bowls: list[SceneObject] | None = None) -> Scene:
    return Scene("s01", "images/s01.png", 640, 480, (*(_bowls() if bowls is None else bowls), *objects))


def _full_scene() -> Scene:
    """2 bowls, 3 bottles and 3 fruits, laid out so that every template applies.

    Bottles (y 150) at x 100 (capsule 1/4), 300 (pill 2/4), 500 (pill 3/4); fruits (y 300): a red apple at
    x 200, a yellow pear at 350, a green apple at 440 (90 px from the pear, the red apple 150).
    """
    return _scene(
        _bottle(2, 100, content="capsule", fill="1/4"),
        _bottle(3, 300, content="pill", fill="2/4"),
        _bottle(4, 500, content="pill", fill="3/4"),
        SceneObject(5, "apple", _box(200, 300), color="red"),
        SceneObject(6, "pear", _box(350, 300), color="yellow"),
        SceneObject(7, "apple", _box(440, 300), color="green"),
    )


def _random_scene(rng: np.random.Generator, number: int) -> Scene:
    """Two bowls of different colours, 0-3 bottles (the empty one included) and 0-3 fruits, anywhere."""
    colors = rng.choice(len(COLORS["bowl"]), size=2, replace=False)
    objects = [
        SceneObject(i, "bowl", _box(rng.uniform(60, 580), rng.uniform(380, 420), 100, 80), COLORS["bowl"][c])
        for i, c in enumerate(colors)
    ]
    for _ in range(rng.integers(0, 4)):
        content = CONTENTS[rng.integers(len(CONTENTS))]
        fill = FILLS_OF[content][rng.integers(len(FILLS_OF[content]))]
        objects.append(_bottle(len(objects), rng.uniform(30, 610), rng.uniform(30, 330), content, fill))
    for _ in range(rng.integers(0, 4)):
        kind = FRUITS[rng.integers(len(FRUITS))]
        color = COLORS[kind][rng.integers(len(COLORS[kind]))]
        box = _box(rng.uniform(30, 610), rng.uniform(30, 330))
        objects.append(SceneObject(len(objects), kind, box, color))
    return Scene(f"r{number:02d}", f"images/r{number:02d}.png", 640, 480, tuple(objects))


def _scenes() -> list[Scene]:
    rng = np.random.default_rng(0)
    return [_full_scene(), *(_random_scene(rng, n) for n in range(30))]


def _texts(scene: Scene) -> set[str]:
    return {i.text for i in scene_instructions(scene)}


def _object_parts(scene: Scene) -> set[str]:
    return {i.object_part for i in scene_instructions(scene)}


def test_templates_are_the_papers():
    assert TEMPLATES == PAPER_TEMPLATES
    assert SOUND_TEMPLATES == (1, 4)
    assert WEIGHT_WORDS == {"1/4": "a quarter of", "2/4": "half of", "3/4": "three quarters of"}


def test_full_scene_gives_every_template():
    instructions = scene_instructions(_full_scene())
    assert sorted({i.template for i in instructions}) == [1, 2, 3, 4, 5, 6, 7]
    assert len(instructions) == 30
    assert {
        "Place the bottle with capsule in the left bowl.",
        "Place the right bottle in the left bowl.",
        "Place the bottle on the right of the pear in the right bowl.",
        "Place the bottle with half of pill in the right bowl.",
        "Place the left apple in the right bowl.",
        "Place the apple on the right of the pear in the blue bowl.",
        "Place the apple next to the pear in the red bowl.",
        "Place the green apple in the left bowl.",
    } <= {i.text for i in instructions}
    assert scene_instructions(_full_scene()) == instructions  # deterministic


def test_every_object_part_meets_every_place_of_its_template():
    instructions = scene_instructions(_full_scene())
    for i in instructions:
        places = {"the blue bowl", "the red bowl"} if i.template == 6 else {"the left bowl", "the right bowl"}
        paired = {j.place_part for j in instructions if j.object_part == i.object_part}
        assert paired == places


@pytest.mark.parametrize("scene", _scenes(), ids=lambda s: s.id)
def test_texts_parse_back_into_their_template_and_parts(scene):
    for i in scene_instructions(scene):
        assert parse(i.text) == (i.template, i.object_part, i.place_part)
        assert i.text == f"Place {i.object_part} in {i.place_part}."
        assert i.object_part.startswith("the ")


@pytest.mark.parametrize("scene", _scenes(), ids=lambda s: s.id)
def test_referents_are_unique(scene):
    for i in scene_instructions(scene):
        assert resolve(scene, i.object_part) == [i.target]
        assert resolve(scene, i.place_part) == [i.place]
        assert scene.object(i.place).kind == "bowl"
        assert scene.object(i.target).kind != "bowl"
        assert (i.target_box, i.place_box) == (scene.object(i.target).box, scene.object(i.place).box)


def test_referents_follow_the_geometry():
    scene = _full_scene()
    expected = {
        "the left bowl": [0],
        "the right bowl": [1],
        "the blue bowl": [0],
        "the red bowl": [1],
        "the left bottle": [2],
        "the right bottle": [4],
        "the bottle with capsule": [2],
        "the bottle with pill": [3, 4],
        "the bottle with three quarters of pill": [4],
        "the bottle on the right of the pear": [4],
        "the bottle on the left of the pear": [2, 3],  # two bottles clearly left of it
        "the bottle next to the pear": [3, 4],  # 158 px and 212 px: under 1.5 times
        "the bottle on the right of the apple": [],  # two apples: no reference
        "the apple on the left of the pear": [5],
        "the apple next to the pear": [7],  # 90 px against 150 px
        "the left apple": [5],
        "the left pear": [],  # one pear: no location
        "the green apple": [7],
        "the red banana": [],
    }
    assert {part: resolve(scene, part) for part in expected} == expected


@pytest.mark.parametrize("scene", _scenes(), ids=lambda s: s.id)
def test_only_content_and_weight_need_sound(scene):
    bottles = [o.id for o in scene.of_kind("bottle")]
    for i in scene_instructions(scene):
        assert i.sound == (i.template in (1, 4))
        seen = resolve(scene, i.object_part, use_contents=False)
        assert seen == (bottles if i.sound else [i.target])


def test_vision_alone_cannot_tell_the_bottles():
    scene = _full_scene()
    for part in ("the bottle with capsule", "the bottle with a quarter of capsule"):
        assert resolve(scene, part) == [2]
        assert resolve(scene, part, use_contents=False) == [2, 3, 4]


def _orange(x: float = 200, y: float = 300) -> SceneObject:
    return SceneObject(9, "orange", _box(x, y), color="orange")


def test_two_bottles_equally_right_of_the_orange_give_no_relation():
    scene = _scene(_orange(200), _bottle(2, 400, 100), _bottle(3, 400, 250))
    assert resolve(scene, "the bottle on the right of the orange") == [2, 3]
    assert not {i for i in _texts(scene) if "bottle on the" in i or "bottle next" in i}
    assert not {i for i in scene_instructions(scene) if i.template == 2}  # the same x: neither is left


def test_a_borderline_bottle_spoils_the_relation():
    near = MARGIN_PX / 2
    scene = _scene(_orange(200), _bottle(2, 400), _bottle(3, 200 + near, 100, content="capsule"))
    assert resolve(scene, "the bottle on the right of the orange") == [2, 3]
    assert resolve(scene, "the bottle on the left of the orange") == []
    assert not {p for p in _object_parts(scene) if p.endswith(" the orange")}
    clear = _scene(_orange(200), _bottle(2, 400), _bottle(3, 200 - 2 * MARGIN_PX, 100, content="capsule"))
    assert {"the bottle on the right of the orange", "the bottle on the left of the orange"} <= _object_parts(
        clear
    )


def test_two_oranges_give_no_relation():
    other = SceneObject(8, "orange", _box(600, 300), color="orange")
    scene = _scene(_orange(200), other, _bottle(2, 400), _bottle(3, 100, content="capsule"))
    assert resolve(scene, "the bottle on the right of the orange") == []
    assert not {p for p in _object_parts(scene) if p.endswith(" the orange")}
    assert {"the left orange", "the right orange"} <= _object_parts(scene)


@pytest.mark.parametrize(
    ("far", "next_to"),
    [(100 * NEXT_RATIO + 10, True), (100 * NEXT_RATIO - 10, False)],
    ids=["second-far-enough", "second-too-close"],
)
def test_next_to_needs_the_second_nearest_farther(far, next_to):
    scene = _scene(_orange(300, 300), _bottle(2, 300, 200), _bottle(3, 300 + far, 300, content="capsule"))
    assert ("the bottle next to the orange" in _object_parts(scene)) == next_to
    assert resolve(scene, "the bottle next to the orange") == ([2] if next_to else [2, 3])


def test_next_to_has_a_reach():
    scene = _scene(_orange(300, 300), _bottle(2, 300, 300 - NEXT_MAX_PX - 10))
    assert resolve(scene, "the bottle next to the orange") == []
    near = _scene(_orange(300, 300), _bottle(2, 300, 300 - NEXT_MAX_PX + 10))
    assert resolve(near, "the bottle next to the orange") == [2]


def test_location_needs_a_margin():
    scene = _scene(_bottle(2, 100), _bottle(3, 100 + MARGIN_PX / 2, 250), _bottle(4, 400))
    assert resolve(scene, "the left bottle") == [2, 3]
    assert resolve(scene, "the right bottle") == [4]
    assert {p for p in _object_parts(scene) if p.endswith(" bottle")} == {"the right bottle"}
    assert resolve(_scene(_bottle(2, 400)), "the right bottle") == []  # one bottle: no location


def test_bowls_too_close_give_colour_places_only():
    close = _bowls(300, 300 + MARGIN_PX / 2)
    scene = _scene(*_full_scene().objects[2:], bowls=close)
    assert resolve(scene, "the left bowl") == [0, 1]
    instructions = scene_instructions(scene)
    assert instructions
    assert {i.template for i in instructions} == {6}
    assert {i.place_part for i in instructions} == {"the blue bowl", "the red bowl"}


def test_a_content_at_two_fills_gives_weight_but_not_content():
    scene = _scene(
        _bottle(2, 100, content="pill", fill="1/4"),
        _bottle(3, 300, content="pill", fill="3/4"),
        _bottle(4, 500, content="capsule", fill="3/4"),
    )
    parts = {i.object_part: i.target for i in scene_instructions(scene) if i.template in (1, 4)}
    assert parts == {
        "the bottle with capsule": 4,
        "the bottle with a quarter of pill": 2,
        "the bottle with three quarters of pill": 3,
        "the bottle with three quarters of capsule": 4,
    }


def test_the_empty_bottle_is_never_named():
    scene = _scene(_bottle(2, 100, content=EMPTY, fill=EMPTY_FILL), _bottle(3, 400, content="tablet"))
    instructions = scene_instructions(scene)
    assert not [i for i in instructions if "empty" in i.text]
    assert {i.target for i in instructions if i.sound} == {3}
    assert {i.object_part for i in instructions if i.target == 2} == {"the left bottle"}
    assert "empty" not in VOCABULARY
    with pytest.raises(ValueError, match="no object or place part"):
        resolve(scene, "the bottle with empty")


def test_vocabulary_holds_every_generated_word():
    assert VOCABULARY[:2] == ("<pad>", "<unk>")
    assert list(VOCABULARY[2:]) == sorted(set(VOCABULARY[2:]))
    words = set()
    for scene in _scenes():
        for i in scene_instructions(scene):
            words |= set(tokenize(i.text))
    assert words <= set(VOCABULARY)
    assert {"place", "quarters", "cassiae", "next"} <= words


def test_tokenize():
    assert tokenize("Place the apple-on the pear, in the Blue bowl.") == [
        "place",
        "the",
        "apple",
        "on",
        "the",
        "pear",
        "in",
        "the",
        "blue",
        "bowl",
    ]


@pytest.mark.parametrize(
    "text",
    [
        "Put the left bottle in the left bowl.",
        "Place the left bottle in the left bowl",
        "Place the bottle with empty in the left bowl.",
        "Place the bottle with half of pill in the middle bowl.",
        "Place the apple-on the right of the pear in the blue bowl.",
    ],
)
def test_parse_rejects_text_outside_the_templates(text):
    with pytest.raises(ValueError, match="none of the instruction templates") as error:
        parse(text)
    assert all(t in str(error.value) for t in TEMPLATES)


def test_write_then_read(tmp_path):
    scenes = {s.id: s for s in _scenes()}
    instructions = [i for s in scenes.values() for i in scene_instructions(s)]
    path = tmp_path / "instructions.jsonl"
    write_instructions(path, instructions)
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left
    assert read_instructions(path, scenes) == instructions
    record = json.loads(path.read_text().splitlines()[0])
    assert tuple(record) == KEYS


def _good() -> dict:
    return scene_instructions(_full_scene())[0].as_dict()


def _without(key: str) -> dict:
    record = _good()
    del record[key]
    return record


BAD_LINES = {
    "malformed-json": '{"scene": "s01", ',
    "not-an-object": "[1, 2]",
    "missing-key": json.dumps(_without("sound")),
    "no-template": json.dumps(_good() | {"text": "Put the bottle with capsule in the left bowl."}),
    "text-not-a-string": json.dumps(_good() | {"text": 7}),
    "object-part": json.dumps(_good() | {"object_part": "the left bottle"}),
    "place-part": json.dumps(_good() | {"place_part": "the right bowl"}),
    "template": json.dumps(_good() | {"template": 4}),
    "unknown-scene": json.dumps(_good() | {"scene": "s99"}),
    "unknown-target": json.dumps(_good() | {"target": 99}),
    "unknown-place": json.dumps(_good() | {"place": "0"}),
    "target-box": json.dumps(_good() | {"target_box": [0.0, 0.0, 10.0, 10.0]}),
    "place-box": json.dumps(_good() | {"place_box": None}),
    "sound": json.dumps(_good() | {"sound": False}),
}


@pytest.mark.parametrize("line", BAD_LINES.values(), ids=BAD_LINES.keys())
def test_a_bad_line_is_named(tmp_path, line):
    scene = _full_scene()
    good = json.dumps(_good())
    path = tmp_path / "bad.jsonl"
    path.write_text(f"{good}\n{line}\n\n{good}\n")
    with pytest.raises(DatasetError) as error:
        read_instructions(path, {scene.id: scene})
    assert [p.recording for p in error.value.problems] == ["bad.jsonl:2"]
    assert "bad.jsonl" in str(error.value)
    assert "line 2" in str(error.value)


def test_every_bad_line_is_listed(tmp_path):
    scene = _full_scene()
    path = tmp_path / "bad.jsonl"
    path.write_text(f"{json.dumps(_good())}\n" + "\n".join(BAD_LINES.values()) + "\n")
    with pytest.raises(DatasetError) as error:
        read_instructions(path, {scene.id: scene})
    lines = range(2, 2 + len(BAD_LINES))
    assert [p.recording for p in error.value.problems] == [f"bad.jsonl:{n}" for n in lines]
    assert all(f"line {n}" in str(error.value) for n in lines)


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothing.jsonl"):
        read_instructions(tmp_path / "nothing.jsonl", {})


def test_instruction_record_keys():
    i = scene_instructions(_full_scene())[0]
    assert tuple(i.as_dict()) == KEYS
    assert Instruction(**i.as_dict() | {"target_box": i.target_box, "place_box": i.place_box}) == i
