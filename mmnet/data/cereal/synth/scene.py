"""The 'making cereal' scene: the objects (4 milk boxes, 2 cereal boxes, 5 cups), subject styles, camera.

Everything here is drawn from a seed and the thing's own index, so that an object, a subject or a camera
is the same whichever recordings are generated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

INSTANCES = {"cereal": 2, "cup": 5, "milk": 4}
"""Object instances per role, as in the paper."""

# Kinect v1 microphone capsules along the camera's x axis (m), from the device's published geometry.
MIC_X_M = (-0.113, 0.036, 0.076, 0.113)


@dataclass(frozen=True)
class Modes:
    """Resonant modes of a body: frequencies (Hz), 60 dB decay times (s) and relative gains."""

    freqs_hz: tuple[float, ...]
    t60_s: tuple[float, ...]
    gains: tuple[float, ...]


@dataclass(frozen=True)
class SceneObject:
    """One physical object.

    Attributes:
        name: ``<role>_<instance>`` as tracked (``milk_2``).
        role: ``milk``, ``cereal`` or ``cup``.
        size_m: width, depth, height.
        body: the container's modes (cardboard boxes ring low and short, the ceramic cup high and long).
        part: the moving part's modes: the milk box's plastic cap, the cereal box's flap; the cup's rim.
        grains: cereal only: free flakes (PhISEM particle count) and the flake resonance (Hz).
    """

    name: str
    role: str
    size_m: tuple[float, float, float]
    body: Modes
    part: Modes
    grains: tuple[int, float] = (0, 0.0)

    @property
    def rest_z_m(self) -> float:
        """Height of the centre above the table when the object stands on it."""
        return self.size_m[2] / 2


def _modes(
    rng: np.random.Generator, low_hz: float, high_hz: float, t60_s: tuple[float, float], k: int
) -> Modes:
    """``k`` modes log-uniform in a band; gains fall off with frequency (N(0, 10%) jitter on T60)."""
    freqs = np.sort(np.exp(rng.uniform(np.log(low_hz), np.log(high_hz), k)))
    t60 = np.exp(rng.uniform(np.log(t60_s[0]), np.log(t60_s[1]), k)) * rng.normal(1.0, 0.1, k).clip(0.7)
    gains = (low_hz / freqs) ** 0.5 * 10.0 ** (rng.normal(0.0, 10.0, k) / 20.0)
    return Modes(tuple(freqs.round(1)), tuple(t60.round(4)), tuple((gains / gains.max()).round(4)))


def scene_object(seed: int, role: str, instance: int) -> SceneObject:
    """The object ``<role>_<instance>`` (instances count from 1) of the world drawn from ``seed``."""
    if role not in INSTANCES or not 1 <= instance <= INSTANCES[role]:
        raise ValueError(f"no object {role}_{instance}; expected instances 1..{INSTANCES.get(role, 0)}")
    rng = np.random.default_rng([seed, 2, sorted(INSTANCES).index(role), instance])
    name = f"{role}_{instance}"
    if role == "milk":  # 1 l and 0.5 l cartons with a screw cap
        height = float(rng.choice([0.195, 0.24, 0.165]))
        body = _modes(rng, 250.0, 1600.0, (0.008, 0.02), 6)
        return SceneObject(
            name, role, (0.07, 0.07, height), body, _modes(rng, 2200.0, 7500.0, (0.01, 0.03), 6)
        )
    if role == "cereal":
        size = (
            float(rng.uniform(0.19, 0.25)),
            float(rng.uniform(0.06, 0.08)),
            float(rng.uniform(0.27, 0.32)),
        )
        body = _modes(rng, 140.0, 900.0, (0.01, 0.03), 6)
        grains = (int(rng.integers(220, 420)), float(rng.uniform(2200.0, 3800.0)))
        return SceneObject(name, role, size, body, _modes(rng, 300.0, 2500.0, (0.005, 0.015), 5), grains)
    diameter = float(rng.uniform(0.075, 0.09))
    ceramic = _modes(rng, 1400.0, 7500.0, (0.06, 0.2), 7)
    return SceneObject(name, role, (diameter, diameter, float(rng.uniform(0.085, 0.11))), ceramic, ceramic)


@dataclass(frozen=True)
class Style:
    """How one subject makes cereal (the paper's actors were not instructed, so this varies a lot).

    Attributes:
        speed: tempo factor (durations are divided by it).
        side: +1 right-handed (boxes stand right of the cup and are lifted from there), -1 left-handed.
        milk_first: probability of starting with the milk.
        open_all_first: probability of opening both boxes before pouring either.
        leave_open: probabilities of not closing the milk box and the cereal box.
        overlap: probability that a sub-action on the other box starts before the current one ends.
        pause_s: mean pause between sub-actions.
        tilt_while_opening: opens a box held tilted over the cup just before pouring.
        leave_near_cup: puts the milk box down next to the cup after pouring.
        close_in_hand: probability of closing a box still held rather than after putting it down.
        pour_margin_deg: how far past the angle where the contents start to flow the box is tilted.
        pour_reach_m: how much further out and higher than the closest pose over the cup they pour from.
        shake_hz, shake_deg: the cereal box's shaking while pouring.
    """

    speed: float
    side: int
    milk_first: float
    open_all_first: float
    leave_open: tuple[float, float]
    overlap: float
    pause_s: float
    tilt_while_opening: bool
    leave_near_cup: bool
    close_in_hand: float
    pour_margin_deg: float
    pour_reach_m: tuple[float, float]
    shake_hz: float
    shake_deg: float


def subject_style(seed: int, subject: int) -> Style:
    """The style of subject number ``subject`` (from 1) in the world drawn from ``seed``."""
    rng = np.random.default_rng([seed, 0, subject])
    return Style(
        speed=float(rng.uniform(0.7, 1.2)),
        side=int(rng.choice([1, 1, 1, -1])),
        milk_first=float(rng.choice([0.1, 0.85, 0.95])),
        open_all_first=float(rng.choice([0.0, 0.0, 0.6])),
        leave_open=(float(rng.uniform(0.0, 0.15)), float(rng.uniform(0.0, 0.5))),
        overlap=float(rng.uniform(0.1, 0.6)),
        pause_s=float(rng.uniform(0.6, 2.2)),
        tilt_while_opening=bool(rng.random() < 0.5),
        leave_near_cup=bool(rng.random() < 0.35),
        close_in_hand=float(rng.uniform(0.2, 0.8)),
        pour_margin_deg=float(rng.uniform(22.0, 40.0)),
        pour_reach_m=(float(rng.uniform(0.0, 0.06)), float(rng.uniform(0.0, 0.1))),
        shake_hz=float(rng.uniform(2.5, 5.0)),
        shake_deg=float(rng.uniform(4.0, 12.0)),
    )


@dataclass(frozen=True)
class Camera:
    """The Kinect's pose over the table: ``rotation`` ``[3, 3]`` has the camera axes (x right, y down,
    z forward) as columns in the table frame; ``position_m`` ``[3]`` in the table frame (z up)."""

    rotation: np.ndarray
    position_m: np.ndarray

    def to_camera(self, points_m: np.ndarray) -> np.ndarray:
        """Table-frame points ``[..., 3]`` -> camera-frame points ``[..., 3]``."""
        return (points_m - self.position_m) @ self.rotation


def draw_camera(rng: np.random.Generator) -> Camera:
    """The camera across the table facing the subject, about 1 m away and 0.5 m up, aimed at the cup."""
    position = np.array([rng.normal(0.0, 0.05), rng.uniform(0.8, 1.0), rng.uniform(0.45, 0.6)])
    target = np.array([rng.normal(0.0, 0.03), rng.uniform(-0.1, 0.0), 0.05])
    forward = (target - position) / np.linalg.norm(target - position)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return Camera(np.column_stack([right, np.cross(forward, right), forward]), position)
