"""Sorting episodes: one instruction carried out on its scene (the sorting paper, Secs. 5.3 and 7.2).

The robot grounds the place part and the object part. A visual expression names its object: the robot
picks the best box and places it in the bowl. A sound expression ("the bottle with capsule") leaves every
bottle the grounding finds as a candidate: the robot picks each up, performs yaw, roll, pitch and shake
while the arm's microphone records (`Listen`), puts it back, and then picks the bottle whose contents
posterior gives the named content (and fill) the highest probability, and places it.

Strategies (`STRATEGIES`): ``vision`` never listens (the best-scoring candidate); ``all`` listens to every
candidate (the paper's); ``early`` listens in the order of the grounding's scores and stops at the first
bottle whose posterior for the named class reaches a threshold (beyond the paper; the threshold is chosen
on validation scenes, `choose_threshold`), taking the best one heard when none does.

An episode's log (`Episode.as_dict`, one json line) holds the actions in order with their boxes, the
posteriors heard and the outcome; `replay` recomputes the outcome from the log and the scene alone.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from torchvision.ops import box_iou

from mmnet.data.medicines import EMPTY, MEDICINES
from mmnet.data.scenes.instructions import WEIGHT_WORDS, Instruction
from mmnet.data.scenes.scene import Scene, SceneObject
from mmnet.metrics.grounding import IOU_HIT

STRATEGIES = ("vision", "all", "early")
LISTENING = ("yaw", "roll", "pitch", "shake")
"""The actions performed on a picked-up candidate, in the paper's order (Sec. 5.3)."""

Box = tuple[float, float, float, float]
Posterior = dict[tuple[str, str], float]
"""Contents posterior: ``(content, fill) -> probability`` over the contents model's classes."""
Listen = Callable[[SceneObject], Posterior]
"""What the robot hears from one picked-up bottle: the contents model's posterior on a recording."""


@dataclass(frozen=True)
class Grounding:
    """What the grounding model gave for one instruction, in image pixels.

    Attributes:
        place: the place part's box.
        candidates: the object part's boxes, best first, with their probabilities (the first is the one
            box the model grounds the expression to).
    """

    place: Box
    candidates: tuple[tuple[Box, float], ...]


@dataclass
class Episode:
    """One carried-out instruction (see the module docstring); ``as_dict`` is its log line."""

    instruction: int
    scene: str
    text: str
    template: int
    sound: bool
    strategy: str
    place_box: Box
    actions: list[dict] = field(default_factory=list)
    heard: list[dict] = field(default_factory=list)
    chosen_box: Box | None = None
    manipulations: int = 0
    success: bool = False

    def as_dict(self) -> dict:
        return {
            "instruction": self.instruction,
            "scene": self.scene,
            "text": self.text,
            "template": self.template,
            "sound": self.sound,
            "strategy": self.strategy,
            "place_box": list(self.place_box),
            "actions": self.actions,
            "heard": self.heard,
            "chosen_box": list(self.chosen_box) if self.chosen_box is not None else None,
            "manipulations": self.manipulations,
            "success": self.success,
        }


def named_class(object_part: str) -> tuple[str, str | None]:
    """The content, and the fill or None, that a sound expression names.

    ``"the bottle with half of red dates"`` -> ``("red dates", "2/4")``.

    Raises:
        ValueError: when the part names no medicine.
    """
    prefix = "the bottle with "
    rest = object_part[len(prefix) :] if object_part.startswith(prefix) else ""
    fill = None
    for value, words in WEIGHT_WORDS.items():
        if rest.startswith(words + " "):
            fill, rest = value, rest[len(words) + 1 :]
    if rest not in MEDICINES:
        raise ValueError(f"{object_part!r}: expected 'the bottle with [<weight>] <content>', a medicine")
    return rest, fill


def named_probability(posterior: Posterior, content: str, fill: str | None) -> float:
    """The probability of the named content (summed over fills) or content at fill."""
    return float(sum(p for (c, f), p in posterior.items() if c == content and (fill is None or f == fill)))


def object_at(scene: Scene, box: Box) -> SceneObject | None:
    """The object a box picks up: the one it overlaps most, at IoU > 0.5; None when it overlaps none."""
    if not scene.objects:
        return None
    iou = box_iou(torch.tensor([box]), torch.tensor([o.box for o in scene.objects]))[0]
    best = int(iou.argmax())
    return scene.objects[best] if float(iou[best]) > IOU_HIT else None


def hit(box: Box | None, truth: Box) -> bool:
    """Whether ``box`` overlaps ``truth`` at IoU > 0.5."""
    return box is not None and float(box_iou(torch.tensor([box]), torch.tensor([truth]))[0, 0]) > IOU_HIT


def run_episode(
    index: int,
    instruction: Instruction,
    scene: Scene,
    grounding: Grounding,
    listen: Listen,
    strategy: str,
    threshold: float = 1.0,
) -> Episode:
    """Carry out one instruction with ``strategy`` (`STRATEGIES`); ``threshold`` applies to ``early``."""
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy={strategy!r}: expected one of {STRATEGIES}")
    episode = Episode(
        index, scene.id, instruction.text, instruction.template, instruction.sound, strategy, grounding.place
    )
    boxes = [box for box, _ in grounding.candidates]
    chosen = boxes[0] if boxes else None
    if instruction.sound and strategy != "vision" and boxes:
        content, fill = named_class(instruction.object_part)
        best = -1.0
        for box in boxes:
            probability = _listen_to(episode, scene, box, listen, content, fill)
            if probability > best:
                best, chosen = probability, box
            if strategy == "early" and probability >= threshold:
                break
    if chosen is not None:
        episode.actions += [
            {"action": "pick", "box": list(chosen)},
            {"action": "place", "box": list(grounding.place)},
        ]
    episode.chosen_box = chosen
    episode.success = hit(chosen, instruction.target_box) and hit(grounding.place, instruction.place_box)
    return episode


def _listen_to(
    episode: Episode, scene: Scene, box: Box, listen: Listen, content: str, fill: str | None
) -> float:
    """Pick up the candidate at ``box``, perform the listening actions, put it back; the named class's
    probability (0 for something that is not a bottle: it makes no bottle's sound)."""
    episode.actions.append({"action": "pick", "box": list(box)})
    episode.actions += [{"action": a} for a in LISTENING]
    episode.actions.append({"action": "place", "box": list(box)})
    episode.manipulations += 1
    held = object_at(scene, box)
    bottle = held if held is not None and held.kind == "bottle" else None
    posterior = listen(bottle) if bottle is not None else {}
    probability = named_probability(posterior, content, fill)
    top = max(posterior.items(), key=lambda item: item[1]) if posterior else None
    episode.heard.append(
        {
            "box": list(box),
            "object": held.id if held is not None else None,
            "named": probability,
            "top": [list(top[0]), top[1]] if top else None,
            "recognised": recognised(posterior, bottle, by_fill=fill is not None) if bottle else None,
        }
    )
    return probability


def recognised(posterior: Posterior, bottle: SceneObject, by_fill: bool) -> bool:
    """Whether the posterior's most probable class is the bottle's own: its content (the posterior summed
    over fills), or with ``by_fill`` its content and fill."""
    if not by_fill:
        totals: dict[str, float] = {}
        for (c, _), p in posterior.items():
            totals[c] = totals.get(c, 0.0) + p
        return max(totals, key=totals.get) == bottle.content
    truth = (bottle.content, None if bottle.content == EMPTY else bottle.fill)
    return max(posterior, key=posterior.get) == truth


def replay(log: dict, scene: Scene, instruction: Instruction) -> bool:
    """The success of a logged episode recomputed from its actions: the last pick's box is the object
    moved, the last place's box the bowl it went to, each right at IoU > 0.5 with the scene's truth."""
    picks = [a["box"] for a in log["actions"] if a["action"] == "pick"]
    places = [a["box"] for a in log["actions"] if a["action"] == "place"]
    if not picks or not places:
        return False
    target = scene.object(instruction.target).box
    bowl = scene.object(instruction.place).box
    return hit(tuple(picks[-1]), target) and hit(tuple(places[-1]), bowl)


def choose_threshold(
    success_at: Callable[[float], tuple[float, float]],
    manipulate_all: float,
    tolerance: float,
    grid: Sequence[float] = tuple(np.round(np.arange(0.3, 1.0, 0.05), 2)) + (0.99,),
) -> float:
    """The lowest threshold whose success (on validation episodes) is within ``tolerance`` of
    manipulating every candidate; ``success_at(threshold) -> (success, mean manipulations)``."""
    for threshold in grid:
        if success_at(float(threshold))[0] >= manipulate_all - tolerance:
            return float(threshold)
    return 1.0
