"""The bottle paper's classes (audio-visual robotic sorting, Sec. 6.2), shared by the datasets that name
them: the bottle clips (`mmnet.data.bottles`) and the sorting scenes (`mmnet.data.scenes`).

11 medicines at 1/4, 2/4 or 3/4 of the bottle's capacity, and the empty bottle, which has no fill level.
"""

from __future__ import annotations

CONTENTS = (
    "alcohol",
    "capsule",
    "cicada slough",
    "empty",
    "hawthorn",
    "oyster",
    "particle",
    "pill",
    "red dates",
    "semen cassiae",
    "tablet",
    "wax pill",
)
EMPTY = "empty"
MEDICINES = tuple(c for c in CONTENTS if c != EMPTY)
"""The 11 contents an instruction can name (the empty bottle has no ``<content>``)."""
FILLS = ("1/4", "2/4", "3/4")
EMPTY_FILL = "0"
"""The empty bottle's only fill value."""
FILLS_OF = {content: (EMPTY_FILL,) if content == EMPTY else FILLS for content in CONTENTS}


def content_fill(content: str, fill: str) -> str:
    """``("pill", "2/4")`` -> ``"pill 2/4"``; the empty bottle -> ``"empty"``."""
    return EMPTY if content == EMPTY else f"{content} {fill}"


CONTENT_FILLS = tuple(content_fill(c, f) for c, fills in FILLS_OF.items() for f in fills)
"""The 34 content-at-fill classes (``"pill 2/4"``; ``"empty"``), in `CONTENTS` then `FILLS` order."""
