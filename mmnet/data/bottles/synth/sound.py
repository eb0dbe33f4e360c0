"""The sound of one bottle action at 16 kHz: contents (PhISEM), liquid, the bottle, robot, room, microphone.

Signal models from shared/SYNTHESIS.md:

- Solid contents follow Cook's PhISEM particle model. The system energy follows the motion (gravity
  turning in the bottle's frame makes the contents flow, accelerations above a content's lift threshold
  throw them against the walls) and decays with ``system_tau_ms``; with probability ``N / 1024`` per
  44.1 kHz sample a collision adds ``log(N) / log(4) * 40 / N`` times the energy to a sound level that
  decays with ``sound_tau_ms``; the level times noise rings the grains' two-pole resonators (several for
  irregular pieces: each collision rings one of them). Time constants and rates are given at any audio
  rate; Cook's per-sample decays ``d`` at 44.1 kHz are ``tau = -1 / (44100 ln d)``.
- A fuller bottle leaves fewer particles free to move (``N_free = N_full * fill * (1 - fill)^0.5``) over a
  shorter free path (injected energy times ``(1 - fill)^0.6``), damps their collisions (shorter decays,
  broader resonances) and the bottle's own modes: weaker and duller.
- Collisions also ring the bottle (a thin-walled plastic medicine bottle: five modes from 1.3 to 6.8 kHz,
  T60 20-45 ms, jittered per trial; gains by where the hand holds it), as coins ring a mug in PhISEM.
- Alcohol sloshes: low-passed noise following the motion, through the air cavity's resonance (rising as the
  bottle fills, ``f ~ 1 / sqrt(air volume)``), with Minnaert bubbles ``f ~ 3.26 / R`` (R 0.8-5 mm).
- The empty bottle only rings where the hand slips at the reversals and where the arm's vibration
  reaches it; every bottle picks up the arm's vibration, damped by what it holds.
- Per trial, besides the motion's and the contents' jitter: where the fingers cover the bottle (a broad
  +-3 dB peak or dip), the recording level (2.5 dB), the lab's background level; the robot's noise is
  `bottles_motion.motor_noise`; the microphone adds its hiss.

Look-alike groups are deliberate: pill / tablet (small hard pieces ringing near 4.5 kHz), hawthorn / red
dates (large, soft-ish dried fruit ringing low), particle / semen cassiae (many small grains), cicada
slough / empty (almost nothing to hear).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from mmnet.data.bottles.synth.motion import RATE_HZ, Motion, motor_noise, robot_motion
from mmnet.data.medicines import EMPTY
from mmnet.data.signals import add_at, bubble

LN1000 = float(np.log(1000.0))
COOK_RATE_HZ = 44100.0
"""The rate at which PhISEM's collision probability ``N / 1024`` per sample is defined."""
MIC_NOISE_RMS = 2.5e-4
"""The microphone's and preamplifier's own hiss, about -72 dBFS."""
ROOM_RMS = (2e-3, 1e-2)
"""The range of the lab's background level before the preamplifier's `GAIN` (-62 to -48 dBFS after)."""
LEVEL_SD_DB = 2.5
"""Trial-to-trial variation of the recording level (the bottle's distance to the microphone)."""
BOTTLE_HZ = (1320.0, 2580.0, 3870.0, 5260.0, 6800.0)
BOTTLE_T60_S = (0.045, 0.038, 0.032, 0.026, 0.02)
BOTTLE_GAINS = (1.0, 0.8, 0.6, 0.45, 0.3)
PEAK = 0.95
"""The preamplifier's soft limit (full scale 1): nothing clips."""
GAIN = 0.4
"""The preamplifier's gain (-8 dB), set so that the loudest shakes stay below its soft limit."""
TOSS_WEIGHT = 5.0
"""Energy fed by 1 g of acceleration above the lift threshold, against 1 rad/s of gravity turning."""
GRAIN_LEVEL = 0.024
"""Output scale of the contents, before the preamplifier's `GAIN`."""
BOTTLE_LEVEL = 6.0
"""Output scale of the bottle's modes against the grains'."""
ARM_COUPLING = 0.25
"""Share of the joints' noise that reaches the bottle through the hand as vibration."""
LIQUID_DAMPING = 0.85
"""How much a full bottle of liquid shortens the bottle's modes (the wall is wetted all round)."""


@dataclass(frozen=True)
class Grains:
    """PhISEM parameters of one solid content.

    Attributes:
        n_full: pieces in a full bottle.
        resonances_hz: the pieces' resonance frequencies (one per collision, drawn at random).
        bandwidth_hz: the resonances' -3 dB bandwidth (soft or irregular pieces ring broadly; a Cook
            pole radius r at 44.1 kHz is ``-ln(r) * 44100 / pi``).
        sound_tau_ms: decay of one collision's sound (hard pieces ring longer).
        system_tau_ms: decay of the contents' kinetic energy once the motion stops feeding it.
        gain: loudness per unit of energy (mass and hardness).
        wall: how strongly the collisions ring the bottle's modes (heavy, hard pieces more).
        flow: how readily gravity turning in the bottle makes them slide and tumble.
        lift_m_s2: the acceleration above which they are thrown against the walls.
        damping: how much a full bottle of them shortens the bottle's modes (mass loading the wall).
    """

    n_full: float
    resonances_hz: tuple[float, ...]
    bandwidth_hz: float
    sound_tau_ms: float
    system_tau_ms: float
    gain: float
    wall: float
    flow: float
    lift_m_s2: float
    damping: float


GRAINS = {
    "capsule": Grains(240, (2300.0, 3300.0), 700.0, 0.5, 25.0, 0.6, 0.6, 0.8, 2.0, 0.4),
    "cicada slough": Grains(400, (5200.0, 6900.0), 2600.0, 0.15, 12.0, 0.18, 0.05, 0.6, 0.8, 0.1),
    "hawthorn": Grains(120, (1250.0, 2200.0), 1100.0, 0.3, 15.0, 0.9, 0.3, 0.7, 2.5, 0.5),
    "oyster": Grains(150, (3500.0, 4900.0, 6600.0), 650.0, 0.45, 18.0, 1.1, 0.6, 0.6, 3.0, 0.6),
    "particle": Grains(3000, (6000.0,), 2200.0, 0.25, 14.0, 0.45, 0.2, 1.0, 1.5, 0.7),
    "pill": Grains(800, (4600.0,), 520.0, 0.45, 20.0, 0.75, 0.5, 1.0, 2.0, 0.6),
    "red dates": Grains(40, (1100.0, 2000.0), 1050.0, 0.35, 16.0, 1.0, 0.35, 0.6, 3.0, 0.5),
    "semen cassiae": Grains(6000, (5500.0,), 1100.0, 0.35, 16.0, 0.55, 0.3, 1.0, 1.5, 0.7),
    "tablet": Grains(300, (4400.0, 5300.0), 600.0, 0.45, 20.0, 0.8, 0.55, 0.8, 2.5, 0.6),
    "wax pill": Grains(25, (1600.0,), 1400.0, 0.25, 14.0, 0.8, 0.4, 0.35, 3.5, 0.5),
}
"""Capsules light and hollow; cicada slough papery and faint; hawthorn and red dates large soft-ish dried
fruit; oyster shell pieces hard and irregular; particle fine granules; pills small, hard and round;
semen cassiae many small hard seeds; tablets hard discs; wax pills a few large waxy balls that roll."""


def _decay(tau_ms: float) -> float:
    return float(np.exp(-1000.0 / (tau_ms * RATE_HZ)))


def _resonator(x: np.ndarray, freq_hz: float, bandwidth_hz: float) -> np.ndarray:
    """Cook's grain filter ``(1 - z^-2) / (1 + a1 z^-1 + a2 z^-2)``, scaled to unit gain at ``freq_hz``."""
    r = np.exp(-np.pi * bandwidth_hz / RATE_HZ)
    b, a = [1.0, 0.0, -1.0], [1.0, -2.0 * r * np.cos(2 * np.pi * freq_hz / RATE_HZ), r * r]
    peak = np.abs(signal.freqz(b, a, [freq_hz], fs=RATE_HZ)[1][0])
    return signal.lfilter(b, a, x) / peak


def rattle(
    grains: Grains, fill: float, motion: Motion, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """PhISEM for one solid content at ``fill`` (fraction of the bottle, 0-1).

    Returns:
        The grains' sound ``[N]`` and the collisions' force on the wall ``[N]`` (to ring the bottle).
    """
    n = len(motion.accel_m_s2)
    headspace = 1.0 - fill
    free = max(grains.n_full * fill * headspace**0.5 * rng.lognormal(0.0, 0.3), 2.0)
    lift = grains.lift_m_s2 * rng.normal(1.0, 0.1)
    toss = TOSS_WEIGHT * np.clip(motion.accel_m_s2 - lift, 0.0, None) / 9.81
    flow = grains.flow * motion.tilt_rate_rad_s
    system = _decay(grains.system_tau_ms * (1.0 - 0.4 * fill))
    energy = signal.lfilter([1.0 - system], [1.0, -system], (flow + toss) * headspace**0.6)
    thrown = signal.lfilter([1.0 - system], [1.0, -system], toss / (flow + toss + 1e-6))  # share, 0-1
    hits = rng.random(n) < min(free / 1024.0 * COOK_RATE_HZ / RATE_HZ, 1.0)
    per_hit = np.log(free) / np.log(4.0) * 40.0 / free
    sound = _decay(grains.sound_tau_ms * (1.0 - 0.5 * fill))
    which = rng.integers(0, len(grains.resonances_hz), n)
    bandwidth = grains.bandwidth_hz * (1.0 + 0.8 * fill) * rng.lognormal(0.0, 0.2)
    out, force = np.zeros(n), np.zeros(n)
    for k, freq_hz in enumerate(grains.resonances_hz):
        level = signal.lfilter([1.0], [1.0, -sound], (hits & (which == k)) * per_hit * energy)
        x = level * rng.standard_normal(n)
        out += _resonator(x, freq_hz * rng.normal(1.0, 0.07), bandwidth)
        force += x
    gain = grains.gain * rng.lognormal(0.0, 0.2) * GRAIN_LEVEL
    return gain * out, gain * grains.wall * (0.3 + 1.2 * thrown) * force  # thrown pieces hit the wall hard


def slosh(fill: float, motion: Motion, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Alcohol at ``fill``: the sound ``[N]`` and the splashes' force on the wall ``[N]``."""
    n = len(motion.accel_m_s2)
    headspace = 1.0 - fill
    agitation = 0.6 * motion.tilt_rate_rad_s / 3.14 + motion.accel_m_s2 / 9.81
    agitation = signal.lfilter([0.002], [1.0, -0.998], agitation)  # the liquid lags the bottle
    noise = rng.standard_normal(n)
    low = signal.sosfilt(signal.butter(2, 700.0, "low", fs=RATE_HZ, output="sos"), noise)
    cavity_hz = 420.0 / np.sqrt(headspace) * rng.normal(1.0, 0.04)
    sos = signal.butter(1, [cavity_hz / 1.25, cavity_hz * 1.25], "band", fs=RATE_HZ, output="sos")
    cavity = signal.sosfilt(sos, noise) * 4.0
    out = (low + cavity) * agitation**1.5 * 0.012 * headspace**0.5
    rate_hz = 40.0 * np.clip(agitation - 0.4, 0.0, None) ** 2 * headspace  # only breaking waves trap air
    for start in np.flatnonzero(rng.random(n) < rate_hz / RATE_HZ)[:600]:
        radius_m = float(np.clip(rng.lognormal(np.log(2e-3), 0.4), 8e-4, 5e-3))
        add_at(
            out,
            int(start),
            bubble(radius_m, 0.012 * rng.lognormal(0.0, 0.5) * agitation[start], rng, RATE_HZ),
        )
    splash = rng.standard_normal(n) * agitation**2 * 0.008 * headspace
    return out, splash


def _bottle(force: np.ndarray, damping: float, rng: np.random.Generator) -> np.ndarray:
    """The bottle's modes rung by ``force`` ``[N]``; ``damping`` in [0, 1) shortens their T60."""
    out = np.zeros(len(force))
    for freq_hz, t60_s, gain in zip(BOTTLE_HZ, BOTTLE_T60_S, BOTTLE_GAINS, strict=True):
        freq_hz *= rng.normal(1.0, 0.02)
        t60_s *= (1.0 - damping) * rng.normal(1.0, 0.1)
        r = np.exp(-LN1000 / (t60_s * RATE_HZ))
        a = [1.0, -2.0 * r * np.cos(2 * np.pi * freq_hz / RATE_HZ), r * r]
        out += gain * 10.0 ** (rng.normal(0.0, 3.0) / 20.0) * (1.0 - r) * signal.lfilter([1.0], a, force)
    return out


def _hand_slips(motion: Motion, rng: np.random.Generator) -> np.ndarray:
    """Sparse ticks where the fingers slip a little on the bottle at the reversals."""
    jerk = np.abs(motion.accel_rad_s2) / 20.0
    ticks = rng.random(len(jerk)) < np.clip(jerk, 0.0, 4.0) * 3.0 / RATE_HZ
    return ticks * rng.lognormal(0.0, 0.5, len(jerk)) * 0.1


def _grip(x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Where the fingers cover the bottle this grasp: a broad peak or dip (RBJ peaking biquad, about 3 dB)."""
    freq_hz, gain_db, q = np.exp(rng.uniform(np.log(800.0), np.log(6000.0))), rng.normal(0.0, 3.0), 0.8
    amp, w = 10.0 ** (gain_db / 40.0), 2 * np.pi * freq_hz / RATE_HZ
    alpha = np.sin(w) / (2 * q)
    b = [1 + alpha * amp, -2 * np.cos(w), 1 - alpha * amp]
    a = [1 + alpha / amp, -2 * np.cos(w), 1 - alpha / amp]
    return signal.lfilter(b, a, x)


def _room(n: int, rng: np.random.Generator) -> np.ndarray:
    """The lab's background (air conditioning, other machines): a rumble, its level log-uniform per trial."""
    rms = ROOM_RMS[0] * (ROOM_RMS[1] / ROOM_RMS[0]) ** rng.random()
    return signal.lfilter([np.sqrt(1 - 0.97**2)], [1.0, -0.97], rng.standard_normal(n)) * rms


def render_clip(
    content: str, fill: float, action: str, duration_s: float, rng: np.random.Generator
) -> np.ndarray:
    """The microphone's signal for one action on one bottle.

    Args:
        content: one of `mmnet.data.medicines.CONTENTS`.
        fill: fraction of the bottle's capacity (0 for the empty bottle).
        action: one of `mmnet.data.bottles.layout.ACTIONS`.
        duration_s: the recording's length.

    Returns:
        ``[round(duration_s * 16000)]`` float32 in (-1, 1).
    """
    n = int(round(duration_s * RATE_HZ))
    motion = robot_motion(action, n, rng)
    motor = motor_noise(action, motion, rng)
    if content == EMPTY:
        sound, force, damping = np.zeros(n), np.zeros(n), 0.0
    elif content == "alcohol":
        (sound, force), damping = slosh(fill, motion, rng), LIQUID_DAMPING * fill
    elif content in GRAINS:
        (sound, force), damping = rattle(GRAINS[content], fill, motion, rng), GRAINS[content].damping * fill
    else:
        raise ValueError(f"unknown content {content!r}; expected 'empty', 'alcohol' or one of {list(GRAINS)}")
    force = force + _hand_slips(motion, rng) + ARM_COUPLING * motor
    out = _grip(sound + BOTTLE_LEVEL * _bottle(force, damping, rng), rng) + motor
    out = out * 10.0 ** (rng.normal(0.0, LEVEL_SD_DB) / 20.0) + _room(n, rng)
    out = GAIN * out + MIC_NOISE_RMS * rng.standard_normal(n)
    return (PEAK * np.tanh(out / PEAK)).astype(np.float32)
