"""An object's trajectory as keyframes joined by minimum-jerk moves, plus oscillations and hand tremor.

Frames: the table frame (x to the subject's right, y away from the subject, z up, metres); rotations are
`scipy.spatial.transform.Rotation` taking the object's body frame (z along its height) to the table frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from mmnet.data.signals import min_jerk

RAMP_S = 0.15
"""Rise and fall of an oscillation's amplitude, and of the tremor when an object is grasped or let go."""


@dataclass(frozen=True)
class Oscillation:
    """A sinusoid added to the pose over ``[start_s, end_s]``.

    Attributes:
        rotvec: rotation axis times amplitude (rad), in the body frame if ``body`` else the table frame;
            zero for a translation.
        shift_m: translation amplitude ``[3]`` (table frame).
    """

    start_s: float
    end_s: float
    freq_hz: float
    rotvec: tuple[float, float, float] = (0.0, 0.0, 0.0)
    shift_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    body: bool = False


def _window(t: np.ndarray, start_s: float, end_s: float) -> np.ndarray:
    """0 outside, 1 inside ``[start_s, end_s]``, with minimum-jerk ramps of `RAMP_S` inside the edges."""
    ramp = min(RAMP_S, (end_s - start_s) / 2)
    return min_jerk(t, start_s, start_s + ramp) * (1.0 - min_jerk(t, end_s - ramp, end_s))


@dataclass
class Track:
    """One object's motion; built by appending moves in time order, then sampled.

    Attributes:
        keys: (time s, position ``[3]``, rotation) keyframes; between two, a minimum-jerk move.
        tremor: ``[6, 3, 3]``: per axis (3 translations in m, then 3 rotations in rad) 3 sinusoids of
            (amplitude, frequency Hz, phase): the hand's tremor while the object is held.
        held: [grasp s, release s] intervals (release ``inf`` while still held).
        oscillations: sinusoids added on top of the moves (twisting, shaking).
    """

    keys: list[tuple[float, np.ndarray, Rotation]]
    tremor: np.ndarray
    held: list[list[float]] = field(default_factory=list)
    oscillations: list[Oscillation] = field(default_factory=list)

    @classmethod
    def at_rest(cls, position_m: np.ndarray, rotation: Rotation, rng: np.random.Generator) -> Track:
        """An object standing still at time 0, with its own tremor (0.4-0.8 mm, 0.2-0.3 deg, 1-5 Hz)."""
        amplitude = np.repeat([[0.0008], [0.006]], 3, axis=0) * rng.uniform(0.5, 1.0, (6, 3))
        tremor = np.stack([amplitude, rng.uniform(1.0, 5.0, (6, 3)), rng.uniform(0, 2 * np.pi, (6, 3))], -1)
        return cls([(0.0, np.asarray(position_m, float), rotation)], tremor)

    @property
    def free_s(self) -> float:
        """When the last move ends."""
        return self.keys[-1][0]

    @property
    def position_m(self) -> np.ndarray:
        return self.keys[-1][1]

    @property
    def rotation(self) -> Rotation:
        return self.keys[-1][2]

    @property
    def is_held(self) -> bool:
        return bool(self.held) and self.held[-1][1] == np.inf

    def move(self, start_s: float, end_s: float, position_m=None, rotation: Rotation | None = None) -> float:
        """Stay until ``start_s``, then move to the new pose by ``end_s``; returns ``end_s``."""
        start_s = max(start_s, self.free_s)
        end_s = max(end_s, start_s + 1e-3)
        if start_s > self.free_s:
            self.keys.append((start_s, self.position_m, self.rotation))
        position = self.position_m if position_m is None else np.asarray(position_m, float)
        self.keys.append((end_s, position, self.rotation if rotation is None else rotation))
        return end_s

    def grasp(self, time_s: float) -> None:
        if not self.is_held:
            self.held.append([time_s, np.inf])

    def release(self, time_s: float) -> None:
        if self.is_held:
            self.held[-1][1] = time_s

    def oscillate(self, oscillation: Oscillation) -> None:
        self.oscillations.append(oscillation)

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, Rotation]:
        """Poses at times ``t`` ``[T]`` s: positions ``[T, 3]`` m and ``T`` rotations."""
        times = np.array([k[0] for k in self.keys] + [np.inf])
        positions = np.stack([k[1] for k in self.keys] + [self.position_m])
        rotations = Rotation.concatenate([k[2] for k in self.keys] + [self.rotation])
        i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(self.keys) - 1)
        span = np.where(np.isfinite(times[i + 1]), times[i + 1] - times[i], 1.0)
        s = min_jerk((t - times[i]) / span, 0.0, 1.0)
        position = positions[i] + s[:, None] * (positions[i + 1] - positions[i])
        step = (rotations[i].inv() * rotations[i + 1]).as_rotvec()
        rotation = rotations[i] * Rotation.from_rotvec(step * s[:, None])
        for o in self.oscillations:
            wave = (_window(t, o.start_s, o.end_s) * np.sin(2 * np.pi * o.freq_hz * (t - o.start_s)))[:, None]
            position = position + wave * np.asarray(o.shift_m)
            turn = Rotation.from_rotvec(wave * np.asarray(o.rotvec))
            rotation = rotation * turn if o.body else turn * rotation
        held = sum((_window(t, a, min(b, t[-1] + 1.0)) for a, b in self.held), np.zeros(len(t)))[:, None]
        amplitude, freq, phase = np.moveaxis(self.tremor, -1, 0)
        tremor = (amplitude * np.sin(2 * np.pi * freq * t[:, None, None] + phase)).sum(-1) * held
        return position + tremor[:, :3], Rotation.from_rotvec(tremor[:, 3:]) * rotation


def tilt_deg(rotation: Rotation) -> np.ndarray:
    """Angle between the object's height axis and the table's vertical, degrees ``[T]``."""
    up = rotation.apply([0.0, 0.0, 1.0])
    return np.degrees(np.arccos(np.clip(up[..., 2], -1.0, 1.0)))
