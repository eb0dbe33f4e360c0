"""The exploratory behaviors of CY101 (Sinapov et al. 2014; Tatiya & Sinapov 2019).

Configs use the paper's names (press, lift, drop); the raw layout uses the robot's folder names
(crush, lift_slow, low_drop). `look` records vision only.
"""

from __future__ import annotations

from dataclasses import dataclass

VIDEO_RATE_HZ = 10.0
"""Nominal camera rate of CY101's frames."""


@dataclass(frozen=True)
class Behavior:
    """One exploratory behavior.

    Attributes:
        name: the paper's name (``press``).
        folder: the CY101 folder name (``crush``).
        typical_frames: typical number of video frames at 10 fps in the real data.
        modalities: the streams this behavior records.
    """

    name: str
    folder: str
    typical_frames: int
    modalities: tuple[str, ...] = ("vision", "audio", "haptic")

    @property
    def typical_duration_s(self) -> float:
        return self.typical_frames / VIDEO_RATE_HZ


BEHAVIORS: dict[str, Behavior] = {
    b.name: b
    for b in (
        Behavior("press", "crush", 49),
        Behavior("grasp", "grasp", 18),
        Behavior("hold", "hold", 12),
        Behavior("lift", "lift_slow", 43),
        Behavior("drop", "low_drop", 22),
        Behavior("poke", "poke", 33),
        Behavior("push", "push", 53),
        Behavior("shake", "shake", 61),
        Behavior("tap", "tap", 24),
        Behavior("look", "look", 2, ("vision",)),
    )
}
"""Paper name -> behavior, in the paper's order (look last)."""

BY_FOLDER: dict[str, Behavior] = {b.folder: b for b in BEHAVIORS.values()}

EXTRA_FOLDERS = frozenset({"pre_tap_look", "post_tap_look"})
"""Folders that exist in the real data but belong to no behavior mmnet models."""


def behavior(name: str) -> Behavior:
    """Look a behavior up by its paper name or its CY101 folder name.

    Raises:
        ValueError: naming the unknown behavior and the known ones.
    """
    if name in BEHAVIORS:
        return BEHAVIORS[name]
    if name in BY_FOLDER:
        return BY_FOLDER[name]
    known = ", ".join(f"{b.name} ({b.folder})" for b in BEHAVIORS.values())
    raise ValueError(f"unknown behavior {name!r}; expected one of: {known}")
