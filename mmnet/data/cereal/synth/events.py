"""Short sounds of the cereal scene at 16 kHz: modal impacts, friction, crackle, bubbles, room events.

Models from shared/SYNTHESIS.md: an impact rings the body's modes (damped sinusoids, ``d = ln(1000) / T60``)
weighted by a half-sine force pulse's spectrum; crackle (cardboard tearing, a plastic bag crinkling) is a
Poisson train of micro-impacts through a short impulse response; a bubble of radius R rings near the
Minnaert frequency ``3.26 / R`` with van den Doel's damping and a slight upward chirp. Cap and box sounds
share their parts, as in the real recordings: opening and closing the same box sound alike (cap turns;
the flap rubbing, the bag crinkling) and differ by what only one of them does: the tamper ring's crack
(a fresh carton), the cap coming off, the bag pulled apart (open); the cap seating, the tab snapping
home (close).
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from mmnet.data.cereal.synth.scene import Modes, SceneObject
from mmnet.data.signals import add_at, half_sine_spectrum
from mmnet.data.signals import band_noise as _band_noise

RATE_HZ = 16000
LN1000 = float(np.log(1000.0))
TABLE = Modes(
    (95.0, 180.0, 290.0, 410.0, 620.0, 900.0),
    (0.06, 0.05, 0.04, 0.035, 0.03, 0.02),
    (1, 0.8, 0.6, 0.5, 0.3, 0.2),
)
"""A wooden table top's low modes, rung when something is put down on it."""
FILM = Modes((3200.0, 4700.0, 6100.0), (0.004, 0.003, 0.003), (1.0, 0.8, 0.6))
"""The cereal's plastic inner bag."""
DOOR = Modes((62.0, 110.0, 170.0, 240.0), (0.3, 0.25, 0.2, 0.15), (1.0, 0.7, 0.5, 0.3))


def mix(*parts: np.ndarray) -> np.ndarray:
    """The sum of sounds starting together, as long as the longest."""
    out = np.zeros(max(len(p) for p in parts))
    for part in parts:
        out[: len(part)] += part
    return out


def ring(
    modes: Modes,
    amplitude: float,
    rng: np.random.Generator,
    pulse_s: float = 5e-4,
    pitch: float = 1.0,
    decay: float = 1.0,
) -> np.ndarray:
    """One impact on a body: its modes below Nyquist, ``pitch`` and ``decay`` scaling frequencies and T60."""
    freqs = np.asarray(modes.freqs_hz) * pitch * rng.normal(1.0, 0.015, len(modes.freqs_hz))
    keep = freqs < 0.48 * RATE_HZ
    freqs, t60 = freqs[keep], np.asarray(modes.t60_s)[keep] * decay
    weight = half_sine_spectrum(freqs, pulse_s)
    gains = np.asarray(modes.gains)[keep] * weight * 10.0 ** (rng.normal(0.0, 2.0, len(freqs)) / 20.0)
    t = np.arange(int(min(t60.max(initial=0.01), 0.5) * RATE_HZ) + 1) / RATE_HZ
    phase = rng.uniform(0, 2 * np.pi, (len(freqs), 1))
    modes_t = np.exp(-LN1000 / t60[:, None] * t) * np.sin(2 * np.pi * freqs[:, None] * t + phase)
    return amplitude * (gains[:, None] * modes_t).sum(axis=0) / max(gains.sum(), 1e-9)


def band_noise(n: int, low_hz: float, high_hz: float, rng: np.random.Generator) -> np.ndarray:
    """``[n]`` noise at 16 kHz in a band, about unit RMS (`mmnet.data.signals.band_noise`)."""
    return _band_noise(n, low_hz, high_hz, rng, RATE_HZ)


def bumps(n: int, count: int, rng: np.random.Generator) -> np.ndarray:
    """An irregular envelope of ``count`` overlapping half-sine bumps over ``n`` samples, peak about 1."""
    t = np.linspace(0.0, 1.0, n)
    env = np.zeros(n)
    for centre, width, height in rng.uniform([0.1, 0.15, 0.4], [0.9, 0.5, 1.0], (count, 3)):
        env += height * np.cos(np.pi * (t - centre) / width) * (np.abs(t - centre) < width / 2)
    return env / max(env.max(), 1e-9)


def crackle(
    n: int, rate_hz: float, ir: np.ndarray, envelope: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """Poisson micro-impacts at ``rate_hz`` x envelope, log-normal strengths, through ``ir``."""
    hits = rng.random(n) < rate_hz * envelope / RATE_HZ
    impulses = hits * rng.lognormal(0.0, 0.8, n) * envelope
    return signal.fftconvolve(impulses, ir)[:n]


def _clicks(
    part: Modes, count: int, duration_s: float, level: float, rng: np.random.Generator, pitch: float = 1.0
) -> np.ndarray:
    out = np.zeros(int(duration_s * RATE_HZ) + int(0.05 * RATE_HZ))
    for start in np.sort(rng.uniform(0, duration_s, count)):
        add_at(out, int(start * RATE_HZ), ring(part, level * rng.uniform(0.5, 1.0), rng, 2e-4, pitch, 0.6))
    return out


def _twist(part: Modes, duration_s: float, rng: np.random.Generator) -> np.ndarray:
    """A cap turning: stick-slip micro-clicks at 30-70 Hz through the cap's modes, and thread friction."""
    n = int(duration_s * RATE_HZ)
    env = np.sin(np.pi * np.linspace(0, 1, n)) ** 0.7
    ir = ring(part, 1.0, rng, 2e-4, decay=0.3)
    stick = crackle(n, rng.uniform(30.0, 70.0), ir, env, rng) * 0.024
    return stick + band_noise(n, 1500.0, 6500.0, rng) * env * 0.004


def _cardboard_ir(body: Modes, rng: np.random.Generator) -> np.ndarray:
    ir = ring(body, 1.0, rng, 2e-4, pitch=2.5, decay=0.3)
    ir[0] += 1.5  # the fibres' own broadband snap
    return ir


def event_sound(kind: str, duration_s: float, obj: SceneObject, rng: np.random.Generator) -> np.ndarray:
    """The sound of one scripted event (see `cereal_script.Event`) made by ``obj``."""
    n = max(int(duration_s * RATE_HZ), 1)
    if kind == "grasp":
        touch = ring(obj.body, rng.uniform(0.003, 0.008), rng, 4e-3)
        return mix(touch, band_noise(n, 200.0, 1500.0, rng) * 0.002)
    if kind == "put_down":
        return mix(
            ring(TABLE, rng.uniform(0.03, 0.07), rng, 2e-3), ring(obj.body, rng.uniform(0.015, 0.04), rng)
        )
    if kind == "tamper":  # the tamper-evident ring breaking: a fast series of sharp plastic cracks
        return _clicks(obj.part, int(rng.integers(3, 9)), duration_s, rng.uniform(0.04, 0.1), rng)
    if kind == "twist":
        return _twist(obj.part, duration_s, rng)
    if kind == "cap_off":  # the cap's last click and a little air
        pop = signal.lfilter([0.3], [1, -0.7], rng.standard_normal(int(0.008 * RATE_HZ))) * 0.01
        return mix(ring(obj.part, rng.uniform(0.015, 0.04), rng, 3e-4), pop)
    if kind == "cap_seat":  # the cap seating: lower, louder clicks with the carton's thump
        snap = _clicks(obj.part, 2, 0.05, rng.uniform(0.06, 0.12), rng, pitch=0.8)
        return mix(snap, ring(obj.body, rng.uniform(0.02, 0.04), rng, 1e-3))
    if kind == "tear":  # glued cardboard coming apart: dense, bursty, broadband
        env = bumps(n, int(rng.integers(3, 7)), rng)
        tear = crackle(n, rng.uniform(1000.0, 2500.0), _cardboard_ir(obj.body, rng), env, rng) * 0.02
        return tear + band_noise(n, 1500.0, 7000.0, rng) * env * rng.uniform(0.004, 0.01)
    if kind in ("crinkle", "bag_open"):  # the inner bag folded, or pulled apart: sparser, brighter crackle
        env = bumps(n, int(rng.integers(2, 6)), rng)
        film = ring(FILM, 1.0, rng, 1e-4)
        rate, level = (150.0, 0.02) if kind == "crinkle" else (400.0, 0.03)
        return crackle(n, rng.uniform(rate, 2.5 * rate), film, env, rng) * rng.uniform(level, 2 * level)
    if kind == "rub":  # the flap folded over: cardboard sliding on cardboard
        env = bumps(n, int(rng.integers(2, 5)), rng)
        return band_noise(n, 300.0, 2500.0, rng) * env * rng.uniform(0.006, 0.015)
    if kind in ("tab_snap", "tab_pull"):  # the flap's tab pushed home, or (softer) pulled out
        m = int(0.02 * RATE_HZ)
        fibres = crackle(m, 2000.0, _cardboard_ir(obj.body, rng), np.ones(m), rng) * 0.02
        level = rng.uniform(0.06, 0.12) * (1.0 if kind == "tab_snap" else 0.6)
        return mix(ring(obj.body, level, rng, 1e-3), fibres)
    if kind == "slide":  # the cup scraping over the table
        return band_noise(n, 800.0, 4000.0, rng) * bumps(n, 2, rng) * rng.uniform(0.004, 0.01)
    raise ValueError(f"unknown sound event {kind!r}")


def speech(duration_s: float, level: float, rng: np.random.Generator) -> np.ndarray:
    """A few words: a glottal buzz (100-220 Hz) through two formants that change every syllable (4-6 Hz)."""
    n = int(duration_s * RATE_HZ)
    f0 = rng.uniform(100.0, 220.0) * (1 + 0.05 * np.sin(np.linspace(0, rng.uniform(2, 6), n)))
    buzz = (np.diff(np.floor(np.cumsum(f0) / RATE_HZ), prepend=0.0) > 0).astype(float)
    syllable = int(RATE_HZ / rng.uniform(4.0, 6.0))
    out = np.zeros(n)
    for start in range(0, n, syllable):
        chunk = buzz[start : start + syllable]
        for formant in (rng.uniform(300, 850), rng.uniform(900, 2300)):
            a = [1.0, -2 * 0.97 * np.cos(2 * np.pi * formant / RATE_HZ), 0.97**2]
            out[start : start + syllable] += signal.lfilter([1.0], a, chunk)
        out[start : start + syllable] *= np.sin(np.pi * np.linspace(0, 1, len(chunk))) * rng.uniform(0.3, 1)
    return out * level


def room_event(rng: np.random.Generator) -> np.ndarray:
    """An unrelated sound in the room (a door, steps, a voice, a distant clank), as heard from afar."""
    kind = rng.choice(["door", "steps", "voice", "clank"])
    if kind == "door":
        return ring(DOOR, rng.uniform(0.02, 0.05), rng, 8e-3)
    if kind == "steps":
        out = np.zeros(int(3.5 * RATE_HZ))
        for k in range(int(rng.integers(3, 7))):
            step = ring(TABLE, rng.uniform(0.004, 0.012), rng, 1e-2, pitch=0.6)
            add_at(out, int(k * RATE_HZ / rng.uniform(1.7, 2.2)), step)
        return out
    if kind == "voice":
        return speech(rng.uniform(0.4, 1.2), rng.uniform(0.002, 0.006), rng)
    metal = Modes(
        tuple(np.sort(rng.uniform(800.0, 4000.0, 5))), (0.4, 0.35, 0.3, 0.25, 0.2), (1.0, 0.8, 0.6, 0.5, 0.4)
    )
    return ring(metal, rng.uniform(0.005, 0.02), rng, 3e-4)
