"""What a sorting scene holds: the objects on the table, each with its kind, colour and box.

The paper's scenes (Sec. 6.3): two bowls of different colours, 0-3 visually identical medicine bottles
(each with a content and a fill level the camera cannot see) and 0-3 fruits, seen from above by a Kinect
colour camera (640 x 480). Boxes are ``[x1, y1, x2, y2]`` in pixels of the full image, ``x`` to the right,
``y`` down, ``0 <= x1 < x2 <= width`` and ``0 <= y1 < y2 <= height``.
"""

from __future__ import annotations

from dataclasses import dataclass

from mmnet.data.medicines import CONTENTS, FILLS_OF

WIDTH, HEIGHT = 640, 480
"""The Kinect colour image the generator writes (the reader accepts any size)."""

FRUITS = ("apple", "banana", "lemon", "orange", "pear")
KINDS = ("bowl", "bottle", *FRUITS)
COLORS = {
    "bowl": ("black", "blue", "green", "red", "white", "yellow"),
    "bottle": (),
    "apple": ("green", "red"),
    "banana": ("yellow",),
    "lemon": ("yellow",),
    "orange": ("orange",),
    "pear": ("green", "yellow"),
}
"""The colours each kind comes in; bottles have none (they all look the same)."""


@dataclass(frozen=True)
class SceneObject:
    """One object on the table.

    Attributes:
        id: unique within its scene.
        kind: in `KINDS`.
        box: ``(x1, y1, x2, y2)`` in image pixels (floats).
        color: in ``COLORS[kind]``; ``None`` for bottles.
        content: a bottle's content (in `mmnet.data.medicines.CONTENTS`); ``None`` for other kinds.
        fill: a bottle's fill (in ``FILLS_OF[content]``); ``None`` for other kinds.
    """

    id: int
    kind: str
    box: tuple[float, float, float, float]
    color: str | None = None
    content: str | None = None
    fill: str | None = None

    @property
    def center(self) -> tuple[float, float]:
        x1, y1, x2, y2 = self.box
        return (x1 + x2) / 2, (y1 + y2) / 2

    def as_dict(self) -> dict:
        out = {"id": self.id, "kind": self.kind, "box": [float(v) for v in self.box]}
        if self.kind == "bottle":
            out |= {"content": self.content, "fill": self.fill}
        else:
            out["color"] = self.color
        return out


@dataclass(frozen=True)
class Scene:
    """One tabletop scene: its id, image file (relative to the dataset root), size and objects."""

    id: str
    image: str
    width: int
    height: int
    objects: tuple[SceneObject, ...]

    def of_kind(self, kind: str) -> list[SceneObject]:
        return [o for o in self.objects if o.kind == kind]

    def object(self, object_id: int) -> SceneObject:
        for o in self.objects:
            if o.id == object_id:
                return o
        raise KeyError(f"scene {self.id} has no object {object_id}")

    def as_dict(self) -> dict:
        return {
            "scene": self.id,
            "image": self.image,
            "width": self.width,
            "height": self.height,
            "objects": [o.as_dict() for o in self.objects],
        }


def object_problem(o: dict, width: int, height: int) -> str | None:
    """What is wrong with one object record of a scene json, in words, or None when it is valid."""
    kind = o.get("kind")
    if kind not in KINDS:
        return f"an object kind in {list(KINDS)}, got {kind!r}"
    box = o.get("box")
    if not (isinstance(box, list) and len(box) == 4 and all(isinstance(v, int | float) for v in box)):
        return f"a box [x1, y1, x2, y2] of 4 numbers, got {box!r}"
    x1, y1, x2, y2 = box
    if not (0 <= x1 < x2 <= width and 0 <= y1 < y2 <= height):
        return f"a box inside the {width}x{height} image with x1 < x2 and y1 < y2, got {box}"
    if kind == "bottle":
        content, fill = o.get("content"), o.get("fill")
        if content not in CONTENTS:
            return f"a bottle content in {list(CONTENTS)}, got {content!r}"
        if fill not in FILLS_OF[content]:
            return f"a fill in {list(FILLS_OF[content])} for {content}, got {fill!r}"
    elif o.get("color") not in COLORS[kind]:
        return f"a {kind} colour in {list(COLORS[kind])}, got {o.get('color')!r}"
    return None


def scene_from_dict(record: dict) -> Scene:
    """A `Scene` from a validated scene json record (see `object_problem`)."""
    objects = tuple(
        SceneObject(
            id=int(o["id"]),
            kind=o["kind"],
            box=tuple(float(v) for v in o["box"]),
            color=o.get("color"),
            content=o.get("content"),
            fill=o.get("fill"),
        )
        for o in record["objects"]
    )
    return Scene(record["scene"], record["image"], int(record["width"]), int(record["height"]), objects)
