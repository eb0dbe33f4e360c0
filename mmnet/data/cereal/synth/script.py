"""One performance of 'making cereal': which sub-actions, when, how the objects move, what sounds happen.

A subject's `Style` picks the order (milk or cereal first, or both boxes opened before pouring), which box
is left open, overlaps between sub-actions on different boxes and the pauses. Each sub-action is a
preparation (grasp, lift, carry: garbage time) then its labelled core; the sounds of a core are discrete
`Event` s placed inside it, while pouring sounds follow the box's tilt (see `cereal_sound`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from mmnet.data.cereal.layout import ROLES
from mmnet.data.cereal.synth.scene import SceneObject, Style
from mmnet.data.cereal.synth.track import Oscillation, Track

GRASP_S = 0.2
"""The hand closing on an object before it moves; preparations allow 0.3 s for it."""


@dataclass(frozen=True)
class Event:
    """A discrete sound: ``kind`` (tamper, twist, cap_off, cap_seat, tear, bag_open, crinkle, rub, tab_pull,
    tab_snap, grasp, put_down, slide) made by the object of ``role`` from ``start_s`` for ``duration_s``."""

    kind: str
    start_s: float
    duration_s: float
    role: str


@dataclass(frozen=True)
class Performance:
    """A scripted recording on the script clock (0 = the nominal first video frame).

    Attributes:
        flow_deg: per box, the tilt (deg) past which its contents flow (lower the fuller it is).
        fill: per box, the fraction of its volume its contents fill.
    """

    duration_s: float
    segments: tuple[tuple[str, float, float], ...]
    events: tuple[Event, ...]
    tracks: dict[str, Track]
    objects: dict[str, SceneObject]
    flow_deg: dict[str, float]
    fill: dict[str, float]


class _Script:
    """Builds one performance: the table layout, then each sub-action appended to the objects' tracks."""

    def __init__(self, style: Style, objects: dict[str, SceneObject], rng: np.random.Generator) -> None:
        self.style, self.objects, self.rng = style, objects, rng
        self.segments: list[tuple[str, float, float]] = []
        self.events: list[Event] = []
        side = style.side
        cup = objects["cup"]
        self.cup_m = np.array([rng.normal(0, 0.03), rng.normal(0, 0.03), cup.rest_z_m])
        y_milk, y_cereal = (0.07, -0.09) if rng.random() < 0.6 else (-0.09, 0.08)
        self.rest_m = {
            "cup": self.cup_m,
            "milk": np.array([side * rng.uniform(0.26, 0.36), y_milk, objects["milk"].rest_z_m]),
            "cereal": np.array([side * rng.uniform(0.3, 0.42), y_cereal, objects["cereal"].rest_z_m]),
        }
        # the cup is round: its tracked yaw is arbitrary; the boxes roughly face the subject
        yaw_deg = {"cup": rng.uniform(-60, 60), "milk": rng.normal(0, 20), "cereal": rng.normal(0, 20)}
        self.yaw = {role: Rotation.from_euler("z", yaw_deg[role], degrees=True) for role in ROLES}
        fill = {"milk": rng.uniform(0.15, 0.95), "cereal": rng.uniform(0.15, 0.95)}
        # the contents reach the spout at a lower angle the fuller the box; fresh ones are still sealed
        self.flow_deg = {"milk": 95.0 - 55.0 * fill["milk"], "cereal": 85.0 - 45.0 * fill["cereal"]}
        self.fill = fill
        self.fresh = {role: bool(rng.random() < 0.25) for role in fill}
        self.tracks = {role: Track.at_rest(self.rest_m[role], self.yaw[role], rng) for role in ROLES}

    def seconds(self, low: float, high: float) -> float:
        """A duration for this subject's tempo."""
        return float(self.rng.uniform(low, high)) / self.style.speed

    def tilted(self, role: str, degrees: float) -> Rotation:
        """Tilted about the table's y axis, the top towards the cup (which stands on the subject's side)."""
        turn = Rotation.from_rotvec([0.0, -self.style.side * np.radians(degrees), 0.0])
        return turn * self.yaw[role]

    def pour_m(self, role: str) -> np.ndarray:
        """Over the cup, to the subject's side of it: the box's centre a little above the cup's rim."""
        lateral, height = (0.07, 0.09) if role == "milk" else (0.1, 0.15)
        lateral, height = lateral + self.style.pour_reach_m[0], height + self.style.pour_reach_m[1]
        x = self.cup_m[0] + self.style.side * (lateral + self.rng.uniform(0.0, 0.03))
        rim = 2 * self.objects["cup"].rest_z_m
        y = self.cup_m[1] + self.rng.normal(0, 0.015)
        return np.array([x, y, rim + height + self.rng.normal(0, 0.015)])

    def hold_m(self, role: str) -> np.ndarray:
        return self.rest_m[role] + [-self.style.side * 0.04, -0.06, self.rng.uniform(0.05, 0.1)]

    def place_m(self, role: str) -> np.ndarray:
        """Where a box is put down: back where it stood, or (some subjects) next to the cup."""
        if role == "milk" and self.style.leave_near_cup:
            near = [self.style.side * self.rng.uniform(0.1, 0.14), self.rng.uniform(-0.06, 0.04), 0.0]
            return np.array([*(self.cup_m[:2] + near[:2]), self.objects[role].rest_z_m])
        return self.rest_m[role] + [self.rng.normal(0, 0.015), self.rng.normal(0, 0.015), 0.0]

    def event(self, kind: str, start_s: float, duration_s: float, role: str) -> float:
        self.events.append(Event(kind, start_s, duration_s, role))
        return start_s + duration_s

    def grasp(self, role: str, time_s: float) -> float:
        track = self.tracks[role]
        track.grasp(time_s)
        self.event("grasp", time_s, 0.05, role)
        return track.move(time_s, time_s + GRASP_S)

    def put_down(self, role: str, start_s: float) -> float:
        track = self.tracks[role]
        place = self.place_m(role)
        above = place + [0.0, 0.0, 0.03]
        time_s = track.move(start_s, start_s + self.seconds(0.5, 0.8), above, self.yaw[role])
        time_s = track.move(time_s, time_s + self.seconds(0.15, 0.25), place)
        self.event("put_down", time_s - 0.01, 0.05, role)
        track.release(time_s + 0.1)
        return time_s + 0.1

    def fidget_cup(self, start_s: float) -> None:
        """Garbage motion: the cup is pushed a few centimetres (no label, but it sounds)."""
        track = self.tracks["cup"]
        self.grasp("cup", start_s)
        shift = np.append(self.rng.normal(0, 0.03, 2), 0.0)
        end_s = track.move(track.free_s, track.free_s + self.seconds(0.4, 0.7), self.cup_m + shift)
        self.event("slide", end_s - 0.5, 0.45, "cup")
        self.cup_m = self.cup_m + shift
        track.release(end_s + 0.1)

    def open(self, role: str, earliest_s: float, then_pour: bool) -> tuple[float, float]:
        track, tilted = self.tracks[role], self.style.tilt_while_opening and then_pour
        lift = tilted or (role == "milk" and self.rng.random() < 0.6)
        prep = 0.3 + (self.seconds(0.8, 1.2) if lift else 0.0)
        start = max(earliest_s, track.free_s + prep)
        time_s = self.grasp(role, start - prep)
        if tilted:
            ajar = self.flow_deg[role] * self.rng.uniform(0.5, 0.85)  # tilted, but not yet pouring
            track.move(time_s, start, self.pour_m(role), self.tilted(role, ajar))
        elif lift:
            track.move(time_s, start, self.hold_m(role))
        end = start + self.seconds(0.1, 0.3)
        if role == "milk":
            if self.fresh[role]:  # the tamper-evident ring breaks only the first time
                end = self.event("tamper", end, self.rng.uniform(0.08, 0.2), role) + 0.05
            end = self._twists(role, end, int(self.rng.integers(2, 5)))
            end = self.event("cap_off", end + self.seconds(0.05, 0.15), 0.06, role) + 0.1
        else:
            if self.fresh[role]:  # the glued flap tears only the first time; then the tab is pulled out
                end = self.event("tear", end, self.seconds(0.3, 0.7), role)
            else:
                end = self.event("tab_pull", end, 0.06, role)
                end = self.event("rub", end + 0.05, self.seconds(0.3, 0.6), role)
            end = self.event("bag_open", end + self.seconds(0.1, 0.3), self.seconds(0.5, 1.2), role) + 0.15
            self._flap_pull(role, start, end)
        self.segments.append((f"open {role} box", start, end))
        if not lift:
            track.release(end)
        elif not then_pour:
            self.put_down(role, end)
        return start, end

    def _twists(self, role: str, start_s: float, count: int) -> float:
        """Cap turns: friction bursts, and the box turning back a little against the hand at each one."""
        time_s = start_s
        for _ in range(count):
            duration = self.seconds(0.22, 0.42)
            self.event("twist", time_s, duration, role)
            rotvec = (0.0, 0.0, np.radians(self.rng.uniform(3.0, 8.0)))
            self.tracks[role].oscillate(
                Oscillation(time_s, time_s + duration, 0.5 / duration, rotvec, body=True)
            )
            time_s += duration + self.seconds(0.08, 0.25)
        return time_s

    def _flap_pull(self, role: str, start_s: float, end_s: float) -> None:
        """The cereal box rocks towards the subject as the flap is pulled, then settles."""
        track = self.tracks[role]
        lean = Rotation.from_rotvec([np.radians(self.rng.uniform(6.0, 15.0)), 0.0, 0.0]) * track.rotation
        back = track.rotation
        track.move(start_s, start_s + 0.3, rotation=lean)
        track.move(end_s - 0.35, end_s, rotation=back)

    def pour(self, role: str, earliest_s: float, then_close_in_hand: bool) -> tuple[float, float]:
        track = self.tracks[role]
        at_cup = track.is_held and np.linalg.norm(track.position_m[:2] - self.cup_m[:2]) < 0.2
        prep = 0.0 if at_cup else self.seconds(0.6, 1.0) + (0.0 if track.is_held else 0.3)
        start = max(earliest_s, track.free_s + prep)
        if not at_cup:
            time_s = start - prep if track.is_held else self.grasp(role, start - prep)
            track.move(time_s, start, self.pour_m(role), self.tilted(role, self.rng.uniform(5, 20)))
        angle = self.flow_deg[role] + self.style.pour_margin_deg + self.rng.normal(0, 5)
        full = track.move(start, start + self.seconds(0.6, 1.0), rotation=self.tilted(role, angle))
        hold = self.seconds(2.5, 6.0) if role == "milk" else self.seconds(3.0, 6.0)
        axis = np.array([0.0, -self.style.side, 0.0])
        if role == "milk":  # slow corrections of the angle as the carton empties
            rotvec = tuple(axis * np.radians(self.rng.uniform(2.0, 5.0)))
            track.oscillate(Oscillation(full, full + hold, self.rng.uniform(0.4, 0.9), rotvec))
        else:
            rotvec = tuple(axis * np.radians(self.style.shake_deg))
            shift = (self.style.side * 0.012, 0.0, 0.008)
            track.oscillate(Oscillation(full, full + hold, self.style.shake_hz, rotvec, shift))
        end = track.move(full + hold, full + hold + self.seconds(0.5, 0.9), rotation=self.tilted(role, 3.0))
        self.segments.append(({"milk": "pour milk", "cereal": "pour cereals"}[role], start, end))
        if not then_close_in_hand:
            self.put_down(role, end)
        return start, end

    def close(self, role: str, earliest_s: float) -> tuple[float, float]:
        track = self.tracks[role]
        in_hand = track.is_held
        prep = self.seconds(0.4, 0.7) if in_hand else 0.3
        start = max(earliest_s, track.free_s + prep)
        if in_hand:
            track.move(start - prep, start, self.hold_m(role), self.yaw[role])
        else:
            self.grasp(role, start - prep)
        if role == "milk":
            end = self._twists(role, start + self.seconds(0.1, 0.2), int(self.rng.integers(3, 7)))
            end = self.event("cap_seat", end, 0.08, role) + 0.1
        else:
            end = self.event("crinkle", start + self.seconds(0.1, 0.3), self.seconds(0.4, 1.0), role)
            end = self.event("rub", end + 0.05, self.seconds(0.3, 0.7), role)
            end = self.event("tab_snap", end + self.seconds(0.05, 0.2), 0.06, role) + 0.15
            self._flap_pull(role, start, end)
        self.segments.append((f"close {role} box", start, end))
        if in_hand:
            self.put_down(role, end)
        else:
            track.release(end)
        return start, end

    def steps(self) -> list[tuple[str, str]]:
        """(sub-action, role) in the order this recording performs them."""
        rng, style = self.rng, self.style
        first, second = ("milk", "cereal") if rng.random() < style.milk_first else ("cereal", "milk")
        if rng.random() < style.open_all_first:
            order = [("open", first), ("open", second), ("pour", first), ("close", first)]
            order += [("pour", second), ("close", second)]
        else:
            order = [(verb, role) for role in (first, second) for verb in ("open", "pour", "close")]
        leave = {role: rng.random() < p for role, p in zip(("milk", "cereal"), style.leave_open, strict=True)}
        return [(verb, role) for verb, role in order if not (verb == "close" and leave[role])]

    def perform(self) -> Performance:
        if self.rng.random() < 0.4:
            self.fidget_cup(self.rng.uniform(0.3, 0.8))
        steps = self.steps()
        previous: tuple[str, float, float] | None = None
        for i, (verb, role) in enumerate(steps):
            following = steps[i + 1] if i + 1 < len(steps) else None
            if previous is None:
                earliest = self.rng.uniform(2.0, 5.0) + self.tracks["cup"].free_s
            elif previous[0] != role and self.rng.random() < self.style.overlap:
                earliest = max(previous[2] - self.seconds(0.2, 0.8), previous[1] + 0.5)
            else:
                earliest = previous[2] + self.rng.gamma(2.0, self.style.pause_s / 2) / self.style.speed
            if verb == "open":
                span = self.open(role, earliest, following == ("pour", role))
            elif verb == "pour":
                in_hand = following == ("close", role) and self.rng.random() < self.style.close_in_hand
                span = self.pour(role, earliest, in_hand)
            else:
                span = self.close(role, earliest)
            previous = (role, *span)
        for role in ROLES:
            if self.tracks[role].is_held:
                self.put_down(role, self.tracks[role].free_s)
        duration = max(t.free_s for t in self.tracks.values()) + self.rng.uniform(2.0, 5.0)
        return Performance(
            duration,
            tuple(self.segments),
            tuple(self.events),
            self.tracks,
            self.objects,
            self.flow_deg,
            self.fill,
        )


def perform(style: Style, objects: dict[str, SceneObject], rng: np.random.Generator) -> Performance:
    """Script one recording of a subject with this style, using these objects (one per role)."""
    return _Script(style, objects, rng).perform()
