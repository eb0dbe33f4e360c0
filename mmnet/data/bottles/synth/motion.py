"""How the robot moves a grasped bottle in each action, and the noise its joints make doing it.

The paper's UR5 turns the bottle back and forth about one joint axis at 3.14 rad/s (Sec. 5.3). Each
action here is a slew-limited square wave of joint speed: constant speed between the turning points,
reversed at the joint's acceleration limit. What the contents feel follows from the axis:

- yaw turns about the last wrist joint, whose axis is close to the bottle's own (the hand holds it some
  15 degrees off): gravity sweeps only a narrow cone in the bottle's frame, and the bottle's centre,
  6 cm off the axis, is barely accelerated;
- roll turns about the forearm's axis through the bottle: gravity sweeps the full angle, the centre
  hardly moves;
- pitch turns about a wrist joint 15 cm behind the bottle: gravity sweeps most of the angle and the
  bottle swings on an arc;
- shake reverses every tenth of a second at a far higher acceleration limit, 20 cm from the axis: the
  turning points throw the contents against the walls (about 1 g).

The joint motors whine at a pitch proportional to joint speed (gear ratio times pole pairs), with the
gearbox's meshing noise and a torque-dependent component at the reversals; each action uses its own joint.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from mmnet.data.signals import band_noise

RATE_HZ = 16000
"""The clips' sample rate (Hz), which the motion is rendered at."""

ANGULAR_SPEED_RAD_S = 3.14
"""The paper's joint speed for every action."""
CONTROL_HZ = 500
"""The robot controller's rate: the motion is computed on it and interpolated to the audio rate."""


@dataclass(frozen=True)
class ActionProfile:
    """How one action moves the bottle, and the joint that does it.

    Attributes:
        amplitude_rad: the sweep from one turning point to the other.
        accel_rad_s2: the joint's acceleration at the turning points.
        lever_m: distance from the rotation axis to the bottle's centre.
        tilt: fraction of the joint's rotation that turns gravity in the bottle's frame (1: a horizontal
            axis; 0.25: the yaw axis, 15 degrees off the bottle's own).
        whine_hz_per_rad_s: the motor's whine frequency per rad/s of joint speed.
        gear_band_hz: the band of the gearbox's meshing noise.
        motor_level: the joint's noise at full speed (amplitude, full scale 1).
    """

    amplitude_rad: float
    accel_rad_s2: float
    lever_m: float
    tilt: float
    whine_hz_per_rad_s: float
    gear_band_hz: tuple[float, float]
    motor_level: float


PROFILES = {
    "yaw": ActionProfile(2.4, 20.0, 0.06, 0.25, 240.0, (1800.0, 5500.0), 0.011),
    "roll": ActionProfile(1.6, 20.0, 0.04, 1.0, 200.0, (1500.0, 5000.0), 0.02),
    "pitch": ActionProfile(1.2, 20.0, 0.15, 0.85, 150.0, (1200.0, 4500.0), 0.028),
    "shake": ActionProfile(0.35, 60.0, 0.20, 0.35, 110.0, (900.0, 4000.0), 0.009),
}


class Motion(NamedTuple):
    """The bottle's motion at the audio rate, each ``[N]``.

    Attributes:
        speed_rad_s: signed joint speed.
        accel_rad_s2: signed joint acceleration.
        tilt_rate_rad_s: how fast gravity turns in the bottle's frame (what makes contents flow).
        accel_m_s2: magnitude of the bottle's acceleration (tangential and centripetal; what throws
            contents against the walls).
    """

    speed_rad_s: np.ndarray
    accel_rad_s2: np.ndarray
    tilt_rate_rad_s: np.ndarray
    accel_m_s2: np.ndarray


def robot_motion(action: str, n: int, rng: np.random.Generator) -> Motion:
    """One execution of ``action`` over ``n`` audio samples, jittered per trial.

    The robot starts 0.1-0.4 s into the recording and stops up to 0.3 s before its end; the first sweep
    starts from the upright bottle (half an amplitude), the others cover the whole amplitude.
    """
    profile = PROFILES[action]
    speed = ANGULAR_SPEED_RAD_S * rng.normal(1.0, 0.02)
    amplitude = profile.amplitude_rad * rng.normal(1.0, 0.05)
    accel = profile.accel_rad_s2 * rng.normal(1.0, 0.05)
    start_s, stop_s = rng.uniform(0.1, 0.4), n / RATE_HZ - rng.uniform(0.0, 0.3)
    t = np.arange(int(n * CONTROL_HZ / RATE_HZ) + 2) / CONTROL_HZ
    sweeps = (t - start_s) * speed / amplitude + 0.5
    target = np.where(np.floor(sweeps) % 2 == 0, speed, -speed) * ((t >= start_s) & (t < stop_s))
    ramp = max(int(round(2.0 * speed / accel * CONTROL_HZ)), 1)
    joint = np.convolve(target, np.ones(ramp) / ramp)[: len(t)]  # reversals at the acceleration limit
    joint_accel = np.gradient(joint, 1.0 / CONTROL_HZ)
    lever = profile.lever_m * rng.normal(1.0, 0.05)
    t_audio = np.arange(n) / RATE_HZ
    return Motion(
        speed_rad_s=np.interp(t_audio, t, joint),
        accel_rad_s2=np.interp(t_audio, t, joint_accel),
        tilt_rate_rad_s=np.interp(t_audio, t, profile.tilt * np.abs(joint)),
        accel_m_s2=np.interp(t_audio, t, lever * np.hypot(joint_accel, joint**2)),
    )


def motor_noise(action: str, motion: Motion, rng: np.random.Generator) -> np.ndarray:
    """The moving joint as the arm's microphone hears it, ``[N]``.

    A whine (three harmonics) at ``whine_hz_per_rad_s * |speed|``, and gear noise in the joint's band
    growing with speed and with torque (the acceleration at the reversals).
    """
    profile = PROFILES[action]
    n = len(motion.speed_rad_s)
    speed = np.abs(motion.speed_rad_s) / ANGULAR_SPEED_RAD_S
    torque = np.abs(motion.accel_rad_s2) / profile.accel_rad_s2
    pitch_hz = profile.whine_hz_per_rad_s * rng.normal(1.0, 0.02) * np.abs(motion.speed_rad_s)
    phase = 2 * np.pi * np.cumsum(pitch_hz) / RATE_HZ
    whine = sum(np.sin(k * phase + rng.uniform(0, 2 * np.pi)) / k for k in (1, 2, 3))
    gear = band_noise(n, *profile.gear_band_hz, rng, RATE_HZ)
    level = profile.motor_level * 10.0 ** (rng.normal(0.0, 2.5) / 20.0)
    balance = rng.lognormal(0.0, 0.3)  # whine against gear noise: lubrication, temperature, wear
    return level * (0.6 * balance * whine * speed + 0.5 / balance * gear * (speed + 0.6 * torque))
