"""What happens physically during one behavior: the gripper's and the object's motion and the forces between.

Every behavior is a timeline sampled at `RATE_HZ` in a table frame (x to the camera's right, z up, metres;
the object starts near x = 0 on the table). The arm follows minimum-jerk segments between waypoints; the
object responds by its mass, stiffness, friction and restitution. Sound, torque and pictures are all
rendered from this one timeline, so the three modalities agree about every event.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from mmnet.data.cy101.synth.objects import ObjectProps
from mmnet.data.signals import min_jerk

RATE_HZ = 500.0
G = 9.81
REST = np.array([0.22, 0.30])
"""Gripper's rest position (x, z) in metres, up and to the right of the object."""
OPEN_M = 0.14
"""Finger aperture when open."""


@dataclass
class Motion:
    """Sampled timeline of one behavior. Arrays are ``[N]`` at `RATE_HZ` unless stated.

    Attributes:
        t: time in seconds from the start of the recording.
        gripper: ``[N, 2]`` gripper (x, z) in metres.
        aperture: finger opening in metres.
        obj: ``[N, 2]`` object base (x, z) in metres.
        tilt: object tilt in radians (0 upright).
        squash: vertical deformation in metres (pressed down or squeezed).
        held: 1 where the gripper carries the object.
        force: ``[N, 2]`` contact force on the gripper from the object (x, z), newtons.
        grip_force: squeeze between the fingers, newtons.
        impacts: (time s, speed m/s) of each contact that rings the object.

    Derived on first use: ``velocity`` and ``accel`` ``[N, 2]`` of the object (m/s, m/s^2: what shakes
    its contents), ``slide_speed`` (m/s over the table while dragged), ``deform_rate`` (m/s of crushing:
    what makes brittle objects crackle), ``motor_load`` (gripper and finger speed, for motor noise).
    """

    t: np.ndarray
    gripper: np.ndarray
    aperture: np.ndarray
    obj: np.ndarray
    tilt: np.ndarray
    squash: np.ndarray
    held: np.ndarray
    force: np.ndarray
    grip_force: np.ndarray
    impacts: list[tuple[float, float]] = field(default_factory=list)

    @cached_property
    def velocity(self) -> np.ndarray:
        return np.gradient(self.obj, 1.0 / RATE_HZ, axis=0)

    @cached_property
    def accel(self) -> np.ndarray:
        return np.gradient(self.velocity, 1.0 / RATE_HZ, axis=0)

    @cached_property
    def slide_speed(self) -> np.ndarray:
        on_table = self.obj[:, 1] < 1e-3
        return np.where(self.held > 0, 0.0, np.abs(self.velocity[:, 0]) * on_table)

    @cached_property
    def deform_rate(self) -> np.ndarray:
        return np.clip(np.gradient(self.squash, 1.0 / RATE_HZ), 0.0, None)

    @cached_property
    def motor_load(self) -> np.ndarray:
        dt = 1.0 / RATE_HZ
        grip_speed = np.linalg.norm(np.gradient(self.gripper, dt, axis=0), axis=1)
        return grip_speed + 0.3 * np.abs(np.gradient(self.aperture, dt))


def path(t: np.ndarray, waypoints: list[tuple[float, np.ndarray]]) -> np.ndarray:
    """Minimum-jerk path through (time, position) waypoints; ``[N, D]``."""
    pos = np.repeat(np.asarray(waypoints[0][1], float)[None], len(t), axis=0)
    for (t0, p0), (t1, p1) in zip(waypoints, waypoints[1:], strict=False):
        pos += min_jerk(t, t0, t1)[:, None] * (np.asarray(p1, float) - np.asarray(p0, float))
    return pos


def _blank(n: int, x0: float) -> dict[str, np.ndarray]:
    return {
        "aperture": np.full(n, OPEN_M),
        "obj": np.tile([x0, 0.0], (n, 1)),
        "tilt": np.zeros(n),
        "squash": np.zeros(n),
        "held": np.zeros(n),
        "force": np.zeros((n, 2)),
        "grip_force": np.zeros(n),
    }


def _carried(t, props, x0, z_of_t, x_of_t=None) -> dict[str, np.ndarray]:
    """State of an object held in a closed gripper whose fingers are at the object's mid-height."""
    n = len(t)
    state = _blank(n, x0)
    x = np.full(n, x0) if x_of_t is None else x_of_t
    state["obj"] = np.stack([x, z_of_t], axis=1)
    state["held"] = np.ones(n)
    grip_n = 12.0
    state["aperture"] = np.full(n, props.width_m - min(grip_n / props.stiffness_n_per_m, 0.3 * props.width_m))
    state["grip_force"] = np.full(n, grip_n)
    gripper = np.stack([x, z_of_t + 0.5 * props.height_m], axis=1)
    return state | {"gripper": gripper}


def _press(t, d, props, x0, rng):
    top = props.height_m
    above = np.array([x0, top + 0.05])
    down = np.array([x0, top - 0.04])
    cmd = path(t, [(0, REST), (0.3 * d, above), (0.65 * d, down), (0.75 * d, down), (0.95 * d, REST)])
    state = _blank(len(t), x0)
    penetration = np.clip(top - cmd[:, 1], 0.0, None)
    force_limit = 25.0
    depth = np.minimum(penetration, force_limit / props.stiffness_n_per_m)
    depth = np.minimum(depth, 0.6 * top)
    state["squash"] = depth
    state["force"][:, 1] = props.stiffness_n_per_m * depth
    gripper = cmd.copy()
    gripper[:, 1] = np.maximum(cmd[:, 1], top - depth)
    touch = t[np.argmax(penetration > 0)] if (penetration > 0).any() else None
    impacts = [(float(touch), 0.08)] if touch is not None else []
    return state | {"gripper": gripper}, impacts


def _grasp(t, d, props, x0, rng):
    mid = 0.5 * props.height_m
    gripper = path(t, [(0, REST), (0.35 * d, np.array([x0, mid + 0.08])), (0.55 * d, np.array([x0, mid]))])
    state = _blank(len(t), x0)
    command = OPEN_M - (OPEN_M - (props.width_m - 0.03)) * min_jerk(t, 0.55 * d, 0.85 * d)
    squeeze = np.clip(props.width_m - command, 0.0, None)
    grip = np.minimum(props.stiffness_n_per_m * squeeze, 15.0)
    state["aperture"] = np.maximum(command, props.width_m - grip / props.stiffness_n_per_m)
    state["grip_force"] = grip
    state["squash"] = 0.3 * (props.width_m - state["aperture"])
    touch = t[np.argmax(squeeze > 0)] if (squeeze > 0).any() else None
    impacts = [(float(touch), 0.05)] if touch is not None else []
    return state | {"gripper": gripper}, impacts


def _hold(t, d, props, x0, rng):
    z = 0.10 + 0.003 * np.sin(2 * np.pi * rng.uniform(0.8, 1.2) * t + rng.uniform(0, 6.3))
    return _carried(t, props, x0, z), []


def _lift(t, d, props, x0, rng):
    z = 0.15 * min_jerk(t, 0.1 * d, 0.9 * d)
    return _carried(t, props, x0, z), []


def _drop(t, d, props, x0, rng):
    height = 0.12
    release = 0.25 * d
    z = np.full(len(t), height)
    impacts = []
    tilt = np.zeros(len(t))
    v, t_now, z0 = 0.0, release, height
    after = t >= release
    # free fall and bounces: each landing loses speed by the restitution
    while t_now < t[-1] and (z0 > 1e-4 or v > 0.05):
        fall = (v + np.sqrt(v**2 + 2 * G * z0)) / G
        seg = (t >= t_now) & (t < t_now + fall)
        tau = t[seg] - t_now
        z[seg] = z0 + v * tau - 0.5 * G * tau**2
        speed = np.sqrt(v**2 + 2 * G * z0)
        t_now += fall
        impacts.append((float(t_now), float(speed)))
        v, z0 = props.restitution * speed, 0.0
        if v < 0.05:
            break
    z[t >= t_now] = 0.0
    z = np.clip(z, 0.0, None)
    if props.height_m > 1.6 * props.width_m and rng.random() < 0.5:  # tall objects may topple on landing
        tilt = np.where(t > impacts[0][0], np.pi / 2 * min_jerk(t, impacts[0][0], impacts[0][0] + 0.3), 0.0)
    state = _blank(len(t), x0)
    state["obj"][:, 1] = z
    state["tilt"] = tilt
    state["held"] = (~after).astype(float)
    state["aperture"] = np.where(after, OPEN_M, props.width_m)
    state["grip_force"] = np.where(after, 0.0, 12.0)
    gripper = np.stack(
        [np.full(len(t), x0), height + 0.5 * props.height_m + 0.03 * min_jerk(t, release, d)], 1
    )
    return state | {"gripper": gripper}, impacts


def _slide(push_m, props, contact_stiffness):
    """Spring-and-friction contact: how far the object slides and the force it pushes back with."""
    static = props.friction * props.mass_kg * G
    stuck = contact_stiffness * push_m < static
    displacement = np.where(stuck, 0.0, push_m - static / contact_stiffness)
    force = np.where(stuck, contact_stiffness * push_m, static)
    return displacement, force


def _poke(t, d, props, x0, rng):
    z = 0.5 * props.height_m
    side = x0 + 0.5 * props.width_m
    gripper = path(
        t,
        [
            (0, REST),
            (0.3 * d, np.array([side + 0.05, z])),
            (0.6 * d, np.array([side - 0.03, z])),
            (0.7 * d, np.array([side - 0.03, z])),
            (0.95 * d, REST),
        ],
    )
    state = _blank(len(t), x0)
    k = min(props.stiffness_n_per_m, 2000.0)
    push = np.clip(side - gripper[:, 0], 0.0, None)
    displacement, force = _slide(push, props, k)
    # the object stays where it was pushed to when the finger withdraws
    displacement = np.maximum.accumulate(displacement)
    state["obj"][:, 0] = x0 - displacement
    state["force"][:, 0] = force * (push > 0)
    state["squash"] = 0.2 * force / props.stiffness_n_per_m
    gripper[:, 0] = np.maximum(gripper[:, 0], side - displacement - force / k)
    touch = t[np.argmax(push > 0)] if (push > 0).any() else None
    return state | {"gripper": gripper}, ([(float(touch), 0.12)] if touch is not None else [])


def _push(t, d, props, x0, rng):
    z = 0.03
    side = x0 + 0.5 * props.width_m
    gripper = path(
        t,
        [
            (0, REST),
            (0.3 * d, np.array([side + 0.03, z])),
            (0.85 * d, np.array([side - 0.12, z])),
            (0.9 * d, np.array([side - 0.12, z + 0.05])),
            (d, REST),
        ],
    )
    state = _blank(len(t), x0)
    engaged = np.clip(side - gripper[:, 0], 0.0, None) * (gripper[:, 1] < 0.5 * props.height_m + z)
    travel = np.maximum.accumulate(engaged)
    state["obj"][:, 0] = x0 - travel
    moving = np.gradient(travel) > 0
    state["force"][:, 0] = np.where(moving, props.friction * props.mass_kg * G, 0.0)
    touch = t[np.argmax(engaged > 0)] if (engaged > 0).any() else None
    return state | {"gripper": gripper}, ([(float(touch), 0.1)] if touch is not None else [])


def _shake(t, d, props, x0, rng):
    freq = rng.uniform(2.3, 2.8)
    envelope = min_jerk(t, 0.1 * d, 0.2 * d) - min_jerk(t, 0.8 * d, 0.9 * d)
    x = x0 + 0.04 * envelope * np.sin(2 * np.pi * freq * (t - 0.1 * d))
    state = _carried(t, props, x0, np.full(len(t), 0.12), x)
    # a loose grip lets the object knock on the fingers at each reversal of the motion
    reversals = 0.1 * d + (np.arange(int(2 * freq * 0.8 * d)) + 0.5) / (2 * freq)
    impacts = [(float(r), 0.15 * float(np.interp(r, t, envelope))) for r in reversals if r < 0.9 * d]
    return state, [i for i in impacts if i[1] > 0.02]


def _tap(t, d, props, x0, rng):
    top = props.height_m
    n_taps = 3
    waypoints = [(0.0, REST), (0.25 * d, np.array([x0, top + 0.04]))]
    period = 0.6 * d / n_taps
    for i in range(n_taps):
        start = 0.28 * d + i * period
        waypoints += [
            (start + 0.4 * period, np.array([x0, top])),
            (start + period, np.array([x0, top + 0.04])),
        ]
    waypoints.append((d, REST))
    gripper = path(t, waypoints)
    state = _blank(len(t), x0)
    contacts = [(0.28 * d + (i + 0.4) * period) for i in range(n_taps)]
    impacts = [(c, 0.5) for c in contacts]
    # each tap is a short contact pulse: a spring of the object's stiffness against the gripper's mass
    pulse_s = np.pi * np.sqrt(0.5 / props.stiffness_n_per_m)
    peak = 0.5 * np.sqrt(0.5 * props.stiffness_n_per_m)
    for c in contacts:
        on = (t >= c) & (t < c + pulse_s)
        state["force"][on, 1] += peak * np.sin(np.pi * (t[on] - c) / pulse_s)
    state["squash"] = state["force"][:, 1] / props.stiffness_n_per_m
    return state | {"gripper": gripper}, impacts


def _look(t, d, props, x0, rng):
    return _blank(len(t), x0) | {"gripper": np.tile(REST, (len(t), 1))}, []


BEHAVIOR_MOTIONS = {
    "crush": _press,
    "grasp": _grasp,
    "hold": _hold,
    "lift_slow": _lift,
    "low_drop": _drop,
    "poke": _poke,
    "push": _push,
    "shake": _shake,
    "tap": _tap,
    "look": _look,
}


def simulate(folder: str, props: ObjectProps | None, duration_s: float, rng: np.random.Generator) -> Motion:
    """Simulate one behavior (by its CY101 folder name) on an object; None is the empty table (no_object)."""
    n = int(round(duration_s * RATE_HZ))
    t = np.arange(n) / RATE_HZ
    x0 = float(rng.normal(0.0, 0.012))
    if props is None:
        gripper = path(t, [(0, REST), (0.5 * duration_s, np.array([x0, 0.1])), (duration_s, REST)])
        state = _blank(n, x0) | {"gripper": gripper}
        impacts = []
    else:
        state, impacts = BEHAVIOR_MOTIONS[folder](t, duration_s, props, x0, rng)
    return Motion(t=t, impacts=impacts, **state)
