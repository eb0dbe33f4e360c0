"""Sorting episodes on hand-made scenes: listening decides where vision cannot, early stopping, replay."""

from __future__ import annotations

import numpy as np
import pytest

from mmnet.data.medicines import FILLS, MEDICINES
from mmnet.data.scenes.instructions import Instruction, scene_instructions
from mmnet.data.scenes.scene import Scene, SceneObject
from mmnet.tasks.sort.episodes import (
    LISTENING,
    Grounding,
    choose_threshold,
    named_class,
    named_probability,
    replay,
    run_episode,
)

BOWLS = (
    SceneObject(0, "bowl", (60.0, 330.0, 190.0, 460.0), color="red"),
    SceneObject(1, "bowl", (420.0, 330.0, 550.0, 460.0), color="blue"),
)


def _scene(bottles: list[tuple[str, str]], xs: list[float] | None = None) -> Scene:
    xs = xs or [100.0 + 160.0 * i for i in range(len(bottles))]
    objects = [
        SceneObject(2 + i, "bottle", (x, 100.0, x + 48.0, 148.0), content=c, fill=f)
        for i, ((c, f), x) in enumerate(zip(bottles, xs, strict=True))
    ]
    return Scene("scene_0000", "images/scene_0000.png", 640, 480, (*BOWLS, *objects))


def _one_hot(bottle: SceneObject) -> dict:
    return {(c, f): float((c, f) == (bottle.content, bottle.fill)) for c in MEDICINES for f in FILLS}


def _sound_instructions(scene: Scene) -> list[Instruction]:
    return [i for i in scene_instructions(scene) if i.sound]


def _grounding(scene: Scene, instruction: Instruction, order: list[int]) -> Grounding:
    """Candidates: every bottle, in ``order`` of their ids, equally likely (vision cannot decide)."""
    bottles = {o.id: o for o in scene.of_kind("bottle")}
    candidates = tuple((bottles[i].box, 1.0 / len(order)) for i in order)
    return Grounding(instruction.place_box, candidates)


def test_vision_cannot_decide_and_sound_does():
    scene = _scene([("capsule", "1/4"), ("pill", "2/4")])
    instruction = next(i for i in _sound_instructions(scene) if i.object_part == "the bottle with pill")
    grounding = _grounding(scene, instruction, order=[2, 3])  # the capsule bottle scores first
    vision = run_episode(0, instruction, scene, grounding, _one_hot, "vision")
    heard = run_episode(0, instruction, scene, grounding, _one_hot, "all")
    assert not vision.success and vision.manipulations == 0
    assert heard.success and heard.manipulations == 2
    assert heard.chosen_box == scene.object(3).box
    names = [a["action"] for a in heard.actions]
    assert names == ["pick", *LISTENING, "place"] * 2 + ["pick", "place"]
    assert [h["object"] for h in heard.heard] == [2, 3] and [h["named"] for h in heard.heard] == [0.0, 1.0]


@pytest.mark.parametrize("seed", range(20))
def test_early_stopping_never_picks_a_wrong_bottle_when_posteriors_are_one_hot(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 4))
    contents = rng.choice(MEDICINES, n, replace=False)
    scene = _scene([(str(c), str(rng.choice(FILLS))) for c in contents])
    for instruction in _sound_instructions(scene):
        order = [int(i) for i in rng.permutation([o.id for o in scene.of_kind("bottle")])]
        grounding = _grounding(scene, instruction, order)
        threshold = float(rng.uniform(0.05, 1.0))
        early = run_episode(0, instruction, scene, grounding, _one_hot, "early", threshold)
        every = run_episode(0, instruction, scene, grounding, _one_hot, "all")
        assert early.success and every.success
        assert early.manipulations == order.index(instruction.target) + 1 <= every.manipulations == n


def test_the_log_replays_to_the_same_success():
    rng = np.random.default_rng(0)
    scene = _scene([("capsule", "1/4"), ("pill", "2/4"), ("tablet", "3/4")])
    outcomes = set()
    for instruction in scene_instructions(scene):
        for strategy in ("vision", "all", "early"):
            order = [int(i) for i in rng.permutation([2, 3, 4])]
            grounding = _grounding(scene, instruction, order)
            if not instruction.sound:  # a visual expression: its box, or a wrong one
                box = instruction.target_box if rng.random() < 0.5 else scene.object(order[0]).box
                grounding = Grounding(grounding.place, ((box, 1.0),))
            if rng.random() < 0.3:  # the wrong bowl
                other = next(b for b in BOWLS if b.box != instruction.place_box)
                grounding = Grounding(other.box, grounding.candidates)
            episode = run_episode(0, instruction, scene, grounding, _one_hot, strategy, 0.5)
            log = episode.as_dict()
            assert replay(log, scene, instruction) == log["success"]
            outcomes.add(log["success"])
    assert outcomes == {True, False}


def test_named_class_reads_content_and_weight():
    assert named_class("the bottle with red dates") == ("red dates", None)
    assert named_class("the bottle with three quarters of wax pill") == ("wax pill", "3/4")
    with pytest.raises(ValueError, match="a medicine"):
        named_class("the left bottle")
    posterior = {("pill", "1/4"): 0.2, ("pill", "2/4"): 0.3, ("tablet", "1/4"): 0.5}
    assert named_probability(posterior, "pill", None) == pytest.approx(0.5)
    assert named_probability(posterior, "pill", "2/4") == pytest.approx(0.3)


def test_threshold_is_the_lowest_within_tolerance():
    success = {0.3: 0.70, 0.35: 0.78, 0.4: 0.795, 0.45: 0.80}
    chosen = choose_threshold(lambda t: (success.get(t, 0.80), 1.0), manipulate_all=0.80, tolerance=0.01)
    assert chosen == 0.4
