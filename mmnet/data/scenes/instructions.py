"""Manipulation instructions of the sorting scenes (audio-visual robotic sorting, Sec. 6.3, Table 1).

An instruction is ``Place <object part> in <place part>.``: the object part refers to the bottle or fruit
to pick up (``the bottle with capsule``), the place part to the bowl to put it in (``the left bowl``,
``the blue bowl``). The paper's seven templates (`TEMPLATES`, numbered 1-7 in Table 1's order) fill
their slots with:

- ``<location>``: ``left`` or ``right``; ``<object>`` and ``<obj>``: a fruit kind (`FRUITS`);
  ``<color>``: a colour (`COLORS`); ``<content>``: one of the 11 `MEDICINES` (the empty bottle is never
  named); ``<weight>``: a fill in words (`WEIGHT_WORDS`: ``half of``);
- ``<relation>``: ``on the right of the R``, ``on the left of the R`` or ``next to the R``, R a fruit kind.

Adjacent slots are joined by one space, as is template 6's hyphen: ``Place the bottle with half of red
dates in the right bowl.``, ``Place the apple on the right of the pear in the blue bowl.``. Templates 1
and 4 (`SOUND_TEMPLATES`) need listening: the bottles look the same, only their sound tells the content.

Every instruction refers to one object only (`resolve`, on box centres, ``x`` to the right):

- ``the left (right) K``: the K with the smallest (largest) centre x, at least `MARGIN_PX` ahead of the
  next K; there must be at least 2 Ks (bowls: the location place parts need the bowls that far apart).
- ``the K on the right of the R``: R is the only fruit of its kind; exactly one K is more than
  `MARGIN_PX` right of R and every other K more than `MARGIN_PX` left of it (on the left: mirrored).
  ``the K next to the R``: the nearest K is at most `NEXT_MAX_PX` from R, the second nearest at least
  `NEXT_RATIO` times as far.
- ``the <color> K``, ``the bottle with <content>``, ``the bottle with <weight> <content>``: exactly one
  object has that colour, content, or content at that fill.

`scene_instructions` pairs every such object part with every place part of its template (templates 1-5
and 7 the two locations, template 6 the two colours). The file is JSON lines, one instruction a line::

    {"scene": "0007", "text": "Place the left bottle in the blue bowl.", ...}

with the keys `KEYS`: ``scene`` (the scene id), ``text``, its ``object_part`` and ``place_part`` and its
``template`` (1-7, as `parse` finds them), ``target`` and ``place`` (object ids in the scene),
``target_box`` and ``place_box`` (those objects' ``[x1, y1, x2, y2]`` in pixels) and ``sound``
(the template is in `SOUND_TEMPLATES`).
"""

from __future__ import annotations

import itertools
import json
import math
import re
from collections.abc import Collection, Iterable
from dataclasses import dataclass
from pathlib import Path

from mmnet.data.medicines import MEDICINES
from mmnet.data.problems import DatasetError, Problem
from mmnet.data.scenes.scene import COLORS, FRUITS, Scene, SceneObject
from mmnet.files import write_text

MARGIN_PX = 20.0
"""Centres closer than this in x are not told apart as left and right (of each other or of a fruit)."""
NEXT_MAX_PX = 200.0
"""``next to the R``: the nearest candidate's centre is at most this far from R's (pixels)."""
NEXT_RATIO = 1.5
"""``next to the R``: the second nearest candidate is at least this many times as far as the nearest."""

TEMPLATES = (
    "Place the bottle with <content> in the <location> bowl.",
    "Place the <location> bottle in the <location> bowl.",
    "Place the bottle <relation> in the <location> bowl.",
    "Place the bottle with <weight><content> in the <location> bowl.",
    "Place the <location><object> in the <location> bowl.",
    "Place the <obj>-<relation> in the <color> bowl.",
    "Place the <color><object> in the <location> bowl.",
)
"""The paper's Table 1, word for word; template ``n`` is ``TEMPLATES[n - 1]``."""
SOUND_TEMPLATES = (1, 4)
"""The templates whose object part names a content or weight: the bottle is only known by its sound."""
WEIGHT_WORDS = {"1/4": "a quarter of", "2/4": "half of", "3/4": "three quarters of"}
"""A bottle's fill (`mmnet.data.medicines.FILLS`) as ``<weight>`` says it."""
LOCATIONS = ("left", "right")
RELATIONS = ("on the right of", "on the left of", "next to")
KEYS = (
    "scene",
    "text",
    "object_part",
    "place_part",
    "template",
    "target",
    "place",
    "target_box",
    "place_box",
    "sound",
)
"""The keys of one instruction's JSON line, in the order `write_instructions` writes them."""

_FILL_OF_WORDS = {words: fill for fill, words in WEIGHT_WORDS.items()}
_SLOTS = {
    "content": MEDICINES,
    "location": LOCATIONS,
    "weight": tuple(WEIGHT_WORDS.values()),
    "object": FRUITS,
    "relation": RELATIONS,
    "reference": FRUITS,
    "color": tuple(sorted({c for colors in COLORS.values() for c in colors})),
}
"""Each slot's fillers (``<obj>`` is ``<object>``; ``<relation>`` is ``<relation> the <reference>``)."""
_SLOT = re.compile(r"<(\w+)>")
_HALVES = re.compile(r"Place (the .+) in (the .+)\.")


def _spelled_out(part: str) -> str:
    """A part of a template with its slots in `_SLOTS` and adjacent slots one space apart.

    ``"the <obj>-<relation>"`` -> ``"the <object> <relation> the <reference>"``.
    """
    for old, new in (
        ("<obj>", "<object>"),
        ("<relation>", "<relation> the <reference>"),
        ("><", "> <"),
        (">-<", "> <"),
    ):
        part = part.replace(old, new)
    return part


def _regex(part: str, named: bool) -> str:
    """The regular expression of a spelled-out part; its slots are groups named after them if ``named``."""
    pieces = _SLOT.split(part)  # odd positions: slot names
    out = []
    for i, piece in enumerate(pieces):
        if i % 2 == 0:
            out.append(re.escape(piece))
        else:
            fillers = "|".join(re.escape(f) for f in sorted(_SLOTS[piece], key=len, reverse=True))
            out.append(f"(?P<{piece}>{fillers})" if named else f"(?:{fillers})")
    return "".join(out)


def _expansions(part: str) -> list[str]:
    """Every object or place part a spelled-out part can give, in the order of its slots' fillers."""
    names = _SLOT.findall(part)
    out = []
    for fillers in itertools.product(*(_SLOTS[name] for name in names)):
        filled = dict(zip(names, fillers, strict=True))
        out.append(_SLOT.sub(lambda m, filled=filled: filled[m[1]], part))
    return out


def _kind(part: str) -> str | None:
    """The kind a spelled-out part names in words (``bowl``, ``bottle``), or None when ``<object>`` does."""
    return "bowl" if part.endswith(" bowl") else "bottle" if "bottle" in part else None


_PARTS = tuple(tuple(_spelled_out(p) for p in _HALVES.fullmatch(t).groups()) for t in TEMPLATES)
"""Each template's spelled-out (object part, place part)."""
_TEXTS = tuple(
    re.compile(rf"Place (?P<object_part>{_regex(o, False)}) in (?P<place_part>{_regex(p, False)})\.")
    for o, p in _PARTS
)
_PART_TEMPLATES = tuple(dict.fromkeys(itertools.chain(*_PARTS)))
"""The 9 different parts: 7 object parts, 2 place parts."""
_PART_PATTERNS = tuple((re.compile(_regex(p, True)), _kind(p)) for p in _PART_TEMPLATES)
_EXPANSIONS = {p: _expansions(p) for p in _PART_TEMPLATES}


@dataclass(frozen=True)
class Instruction:
    """One instruction about one scene.

    Attributes:
        scene: the scene's id.
        text: ``Place <object_part> in <place_part>.``
        object_part: the expression of the object to pick up (``the left bottle``).
        place_part: the expression of the bowl (``the blue bowl``).
        template: its template's number, 1-7 (`TEMPLATES`).
        target: the id of the object ``object_part`` refers to.
        place: the id of the bowl ``place_part`` refers to.
        target_box: the target's ``(x1, y1, x2, y2)`` in image pixels.
        place_box: the bowl's ``(x1, y1, x2, y2)`` in image pixels.
        sound: whether the object part needs listening (``template in SOUND_TEMPLATES``).
    """

    scene: str
    text: str
    object_part: str
    place_part: str
    template: int
    target: int
    place: int
    target_box: tuple[float, float, float, float]
    place_box: tuple[float, float, float, float]
    sound: bool

    def as_dict(self) -> dict:
        """The instruction's JSON line, keys in `KEYS` order."""
        return {
            "scene": self.scene,
            "text": self.text,
            "object_part": self.object_part,
            "place_part": self.place_part,
            "template": self.template,
            "target": self.target,
            "place": self.place,
            "target_box": [float(v) for v in self.target_box],
            "place_box": [float(v) for v in self.place_box],
            "sound": self.sound,
        }


def tokenize(text: str) -> list[str]:
    """The lowercase words of ``text``: ``"Place the pear-next."`` -> ``["place", "the", "pear", "next"]``."""
    return re.sub(r"[.,\-]", " ", text.lower()).split()


def _vocabulary() -> tuple[str, ...]:
    words = {w for t in TEMPLATES for w in tokenize(_SLOT.sub(" ", t))}
    words |= {w for fillers in _SLOTS.values() for f in fillers for w in tokenize(f)}
    return ("<pad>", "<unk>", *sorted(words))


VOCABULARY = _vocabulary()
"""``<pad>``, ``<unk>``, then every word an instruction can hold (`tokenize`), sorted."""


def parse(text: str) -> tuple[int, str, str]:
    """The template number (1-7), object part and place part of an instruction's text.

    Raises:
        ValueError: naming every template tried, when ``text`` fills none of them.
    """
    for template, pattern in enumerate(_TEXTS, 1):
        if m := pattern.fullmatch(text):
            return template, m["object_part"], m["place_part"]
    tried = "; ".join(f"{n}. {t!r}" for n, t in enumerate(TEMPLATES, 1))
    raise ValueError(f"{text!r} fills none of the instruction templates (tried {tried})")


def resolve(scene: Scene, part: str, use_contents: bool = True) -> list[int]:
    """The ids (sorted) of the objects an object or place part may refer to in ``scene``.

    One id when the part is unique (the rules of the module docstring); several when it is ambiguous
    (two bottles both about as far left); none when nothing fits, or when a location has fewer than
    2 objects to tell apart or a relation's reference fruit is not the only one of its kind.
    ``use_contents=False`` ignores the content and weight words (what vision alone can tell): ``the
    bottle with capsule`` then refers to every bottle.

    Raises:
        ValueError: when ``part`` is neither an object part nor a place part of `TEMPLATES`.
    """
    for pattern, kind in _PART_PATTERNS:
        if m := pattern.fullmatch(part):
            slots = m.groupdict()
            objects = scene.of_kind(kind or slots["object"])
            return sorted(o.id for o in _referents(scene, objects, slots, use_contents))
    raise ValueError(f"{part!r} is no object or place part of the instruction templates {TEMPLATES}")


def _referents(
    scene: Scene, objects: list[SceneObject], slots: dict[str, str], use_contents: bool
) -> list[SceneObject]:
    """Those of ``objects`` (of the part's kind) that fit every slot the part fills."""
    if use_contents and "content" in slots:
        objects = [o for o in objects if o.content == slots["content"]]
    if use_contents and "weight" in slots:
        objects = [o for o in objects if o.fill == _FILL_OF_WORDS[slots["weight"]]]
    if "color" in slots:
        objects = [o for o in objects if o.color == slots["color"]]
    if "location" in slots:
        objects = _located(objects, slots["location"])
    if "relation" in slots:
        objects = _related(objects, scene.of_kind(slots["reference"]), slots["relation"])
    return objects


def _located(objects: list[SceneObject], location: str) -> list[SceneObject]:
    """The objects that may be the leftmost (rightmost): within `MARGIN_PX` in x of it; none if < 2."""
    if len(objects) < 2:
        return []
    xs = [(o.center[0] if location == "right" else -o.center[0]) for o in objects]
    return [o for o, x in zip(objects, xs, strict=True) if x > max(xs) - MARGIN_PX]


def _related(
    candidates: list[SceneObject], references: list[SceneObject], relation: str
) -> list[SceneObject]:
    """The candidates that may stand in ``relation`` to the reference; none unless there is one reference.

    On the right (left): none unless one candidate is more than `MARGIN_PX` right (left) of the
    reference, else it and every candidate not more than `MARGIN_PX` left (right) of it. Next to: the
    nearest candidate and those less than `NEXT_RATIO` times as far, none beyond `NEXT_MAX_PX`.
    """
    if len(references) != 1:
        return []
    reference = references[0]
    others = [c for c in candidates if c.id != reference.id]
    if relation == "next to":
        distances = [math.dist(c.center, reference.center) for c in others]
        if not others or min(distances) > NEXT_MAX_PX:
            return []
        nearest = min(distances)
        return [c for c, d in zip(others, distances, strict=True) if d == nearest or d < NEXT_RATIO * nearest]
    sign = 1.0 if relation == "on the right of" else -1.0
    ahead = [sign * (c.center[0] - reference.center[0]) for c in others]
    if not any(a > MARGIN_PX for a in ahead):
        return []
    return [c for c, a in zip(others, ahead, strict=True) if a >= -MARGIN_PX]


def _referred(scene: Scene, parts: Iterable[str]) -> list[tuple[str, int]]:
    """The parts that refer to exactly one object of ``scene``, each with that object's id."""
    out = []
    for part in parts:
        ids = resolve(scene, part)
        if len(ids) == 1:
            out.append((part, ids[0]))
    return out


def scene_instructions(scene: Scene) -> list[Instruction]:
    """Every instruction of `TEMPLATES` whose object and place parts each refer to one object of ``scene``.

    In template order, then in the order of the slots' fillers (`MEDICINES`, `FRUITS`, `LOCATIONS`, ...).
    """
    out = []
    for template, (object_template, place_template) in enumerate(_PARTS, 1):
        places = _referred(scene, _EXPANSIONS[place_template])
        for object_part, target in _referred(scene, _EXPANSIONS[object_template]):
            for place_part, place in places:
                out.append(
                    Instruction(
                        scene=scene.id,
                        text=f"Place {object_part} in {place_part}.",
                        object_part=object_part,
                        place_part=place_part,
                        template=template,
                        target=target,
                        place=place,
                        target_box=scene.object(target).box,
                        place_box=scene.object(place).box,
                        sound=template in SOUND_TEMPLATES,
                    )
                )
    return out


def write_instructions(path: Path | str, instructions: list[Instruction]) -> None:
    """Write ``instructions`` to ``path`` as JSON lines, atomically."""
    write_text(path, "".join(json.dumps(i.as_dict()) + "\n" for i in instructions))


def read_instructions(
    path: Path | str, scenes: dict[str, Scene], skip: Collection[str] = ()
) -> list[Instruction]:
    """Read and check a JSON-lines file of instructions about ``scenes`` (by id); blank lines, and the
    lines about the scenes in ``skip`` (left out of the dataset), are passed over.

    Raises:
        FileNotFoundError: when ``path`` is not a file.
        mmnet.data.problems.DatasetError: naming every bad line (malformed JSON, missing keys, a text
            that fills no template or whose parts or template are not the record's, an unknown scene,
            target or place, boxes other than the scene's, a ``sound`` other than the template's).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing; expected a JSON-lines file of instructions")
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError as error:
        raise DatasetError([Problem(path.name, path, f"a UTF-8 text file ({error})")]) from None
    instructions, problems = [], []
    for number, line in enumerate(lines, 1):
        if not line.strip() or (skip and _scene_of(line) in skip):
            continue
        try:
            instructions.append(_instruction(line, scenes))
        except ValueError as error:
            problems.append(Problem(f"{path.name}:{number}", path, f"{error} on line {number}"))
    if problems:
        raise DatasetError(problems, f"Fix these lines of {path}.")
    return instructions


def _scene_of(line: str) -> object:
    """The ``scene`` of an instruction's JSON line, or None when the line has none."""
    try:
        record = json.loads(line)
    except json.JSONDecodeError:
        return None
    return record.get("scene") if isinstance(record, dict) else None


def _instruction(line: str, scenes: dict[str, Scene]) -> Instruction:
    """One JSON line; ValueError saying what was expected."""
    try:
        record = json.loads(line)
    except json.JSONDecodeError as error:
        raise ValueError(f"a JSON object ({error})") from None
    if not isinstance(record, dict):
        raise ValueError(f"a JSON object, found {type(record).__name__}")
    missing = [k for k in KEYS if k not in record]
    if missing:
        raise ValueError(f"the keys {list(KEYS)}, missing {missing}")
    text = record["text"]
    template, object_part, place_part = _parsed(text)
    parsed = {"object_part": object_part, "place_part": place_part, "template": template}
    for key, value in parsed.items():
        if type(record[key]) is not type(value) or record[key] != value:
            raise ValueError(f"{key} {value!r} (what the text gives), found {record[key]!r}")
    scene = scenes.get(record["scene"]) if isinstance(record["scene"], str) else None
    if scene is None:
        raise ValueError(f"the id of one of the {len(scenes)} scenes given, found {record['scene']!r}")
    target, place = (_scene_object(scene, record, key) for key in ("target", "place"))
    sound = template in SOUND_TEMPLATES
    if record["sound"] is not sound:
        raise ValueError(f"sound {sound} (template {template}), found {record['sound']!r}")
    return Instruction(
        scene.id, text, object_part, place_part, template, target.id, place.id, target.box, place.box, sound
    )


def _parsed(text: object) -> tuple[int, str, str]:
    """`parse` of a record's text; ValueError saying what was expected."""
    if isinstance(text, str):
        try:
            return parse(text)
        except ValueError:
            pass
    raise ValueError(f"a text filling one of the {len(TEMPLATES)} templates, found {text!r}")


def _scene_object(scene: Scene, record: dict, key: str) -> SceneObject:
    """The object ``record[key]`` names (``target`` or ``place``), with its box ``record[key + "_box"]``."""
    object_id, box = record[key], record[f"{key}_box"]
    ids = [o.id for o in scene.objects]
    if type(object_id) is not int or object_id not in ids:
        raise ValueError(f"{key}: an object id of scene {scene.id} (one of {ids}), found {object_id!r}")
    o = scene.object(object_id)
    if not (isinstance(box, list) and all(type(v) in (int, float) for v in box) and box == list(o.box)):
        raise ValueError(f"{key}_box {list(o.box)} (object {o.id}'s box in scene {scene.id}), found {box!r}")
    return o
