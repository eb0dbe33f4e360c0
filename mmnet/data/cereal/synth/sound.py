"""The Kinect array's 4 channels for one performance: events, pouring, handling, the room, the microphones.

Pouring follows the box's tilt past the angle where its contents start to flow. Milk: the stream's noise
through the cup's air column (a quarter-wave resonator, ``f = c / 4 (L + 0.6 r)``, rising as the cup fills),
the carton's glugs (large Minnaert bubbles, 4-8 per second) and small splash bubbles. Cereal: Cook's PhISEM
particle model (many flakes) driven by the flow and the shaking, coloured by the cup's ceramic modes, plus
the flakes left in the box rattling whenever it moves. Handling rustles with the objects' speed. The table
sounds reach the 4 capsules with their geometric delays and gains; the room adds pink-ish noise and
unrelated sounds in garbage time; each capsule adds its own hiss.
"""

from __future__ import annotations

import numpy as np
from scipy import fft, signal

from mmnet.data.cereal.synth.events import (
    RATE_HZ,
    band_noise,
    event_sound,
    ring,
    room_event,
    speech,
)
from mmnet.data.cereal.synth.scene import MIC_X_M, Camera
from mmnet.data.cereal.synth.script import Performance
from mmnet.data.cereal.synth.track import tilt_deg
from mmnet.data.signals import add_at, bubble

SOUND_SPEED_M_S = 343.0
CONTROL_HZ = 100.0
MILK_FLOW_M3_S, CEREAL_FLOW_M3_S = 40e-6, 80e-6
# Kellet's economy pink-noise filter: -3 dB/octave across the audio band
PINK_B = (0.049922035, -0.095993537, 0.050612699, -0.004408786)
PINK_A = (1.0, -2.494956002, 2.017265875, -0.522189400)
LOW_400 = signal.butter(2, 400.0, "low", fs=RATE_HZ, output="sos")
LOW_500 = signal.butter(2, 500.0, "low", fs=RATE_HZ, output="sos")


def _controls(perf: Performance, t: np.ndarray) -> dict[str, np.ndarray]:
    """Per role at times ``t`` (s): tilt (deg), speed (m/s), angular speed (rad/s), acceleration (m/s^2)."""
    out = {}
    for role, track in perf.tracks.items():
        position, rotation = track.sample(t)
        velocity = np.gradient(position, t, axis=0)
        turn = (rotation[:-1].inv() * rotation[1:]).magnitude() * CONTROL_HZ
        out[f"{role}_tilt"] = tilt_deg(rotation)
        out[f"{role}_speed"] = np.linalg.norm(velocity, axis=1)
        out[f"{role}_turn"] = np.append(turn, turn[-1])
        out[f"{role}_accel"] = np.linalg.norm(np.gradient(velocity, t, axis=0), axis=1)
    return out


def _resonate(x: np.ndarray, freq_hz: np.ndarray, r: float = 0.985, block: int = 256) -> np.ndarray:
    """A two-pole resonator whose centre follows ``freq_hz`` ``[N]``, updated every ``block`` samples."""
    out, state = np.empty_like(x), np.zeros(2)
    for start in range(0, len(x), block):
        w = 2 * np.pi * freq_hz[start] / RATE_HZ
        a = [1.0, -2 * r * np.cos(w), r * r]
        out[start : start + block], state = signal.lfilter([1 - r], a, x[start : start + block], zi=state)
    return out


def _milk(
    perf: Performance,
    flow: np.ndarray,
    cup_level_m: np.ndarray,
    ring_gain: np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray:
    """Milk pouring at ``flow`` ``[N]`` (0 to 1) into a cup filled to ``cup_level_m`` ``[N]``; ``ring_gain``
    ``[N]`` scales the air column's ring (cereal already in the cup damps it)."""
    out = np.zeros(len(flow))
    active = np.flatnonzero(flow > 0)
    if not active.size:
        return out
    lo, hi = active[0], active[-1] + 1
    f, level = flow[lo:hi], cup_level_m[lo:hi]
    cup = perf.objects["cup"]
    air_m = cup.size_m[2] - level + 0.6 * cup.size_m[0] / 2
    column = _resonate(rng.standard_normal(hi - lo), SOUND_SPEED_M_S / (4 * air_m)) * 0.1 * ring_gain[lo:hi]
    stream = band_noise(hi - lo, 300.0, 3000.0, rng) * 0.0025 + column
    out[lo:hi] = stream * f**0.8 * rng.uniform(0.4, 1.3)  # down the cup's side, or straight in
    time_s = lo / RATE_HZ
    while time_s < hi / RATE_HZ:  # glugs: air entering the carton
        i = int(time_s * RATE_HZ)
        if flow[i] > 0.4:
            for _ in range(int(rng.integers(1, 4))):
                burst = bubble(rng.uniform(3e-3, 8e-3), rng.uniform(0.008, 0.02) * flow[i], rng, RATE_HZ)
                add_at(out, i + int(rng.uniform(0, 0.02) * RATE_HZ), burst)
        time_s += rng.uniform(0.7, 1.3) / rng.uniform(4.0, 8.0)
    splashes = lo + np.flatnonzero(rng.random(hi - lo) < 120.0 * f / RATE_HZ)
    for i in splashes[:2000]:
        add_at(out, int(i), bubble(rng.uniform(7e-4, 2.5e-3), rng.uniform(0.001, 0.003), rng, RATE_HZ))
    return out


def phisem(drive: np.ndarray, particles: float, freq_hz: float, rng: np.random.Generator) -> np.ndarray:
    """Cook's PhISEM at 16 kHz (decays converted from the 44.1 kHz presets); ``drive`` ``[N]`` >= 0."""
    scale = 44100.0 / RATE_HZ
    sound_decay, system_decay, r = 0.95**scale, 0.999**scale, 0.85**scale
    energy = signal.lfilter([1 - system_decay], [1.0, -system_decay], drive)
    collide = rng.random(len(drive)) < min(particles / 1024.0 * scale, 1.0)
    per_hit = np.log(particles) / np.log(4.0) * 40.0 / particles
    level = signal.lfilter([1.0], [1.0, -sound_decay], collide * per_hit * energy)
    a1, a2 = -2.0 * r * np.cos(2 * np.pi * freq_hz / RATE_HZ), r * r
    return signal.lfilter([1.0, 0.0, -1.0], [1.0, a1, a2], level * rng.standard_normal(len(drive)))


def _colour(x: np.ndarray, ir: np.ndarray) -> np.ndarray:
    ir = ir / (np.abs(ir).sum() + 1e-9)
    ir[0] += 1.0
    return signal.fftconvolve(x, ir)[: len(x)]


def _pouring(
    perf: Performance, c: dict[str, np.ndarray], rate: float, rng: np.random.Generator
) -> np.ndarray:
    """Milk and flakes flowing into the cup while a box is tilted past its flow angle."""
    milk = np.clip((c["milk_tilt"] - perf.flow_deg["milk"]) / 20.0, 0.0, 1.0)
    cereal = np.clip((c["cereal_tilt"] - perf.flow_deg["cereal"]) / 20.0, 0.0, 1.0)
    cup = perf.objects["cup"]
    area = np.pi * (cup.size_m[0] / 2) ** 2
    milk_m = np.cumsum(milk) * MILK_FLOW_M3_S / rate / area
    cereal_m = np.cumsum(cereal) * CEREAL_FLOW_M3_S / rate / area
    in_cup = np.minimum(milk_m + cereal_m, 0.8 * cup.size_m[2])
    out = _milk(perf, milk, in_cup, np.where(cereal_m > 0.005, 0.4, 1.0), rng)
    particles, grain_hz = perf.objects["cereal"].grains
    fill = perf.fill["cereal"]  # a nearly empty box lets out fewer flakes
    flakes = phisem(cereal * (0.5 + c["cereal_turn"] / 1.5), particles * (0.3 + fill), grain_hz, rng)
    ceramic = _colour(flakes, ring(cup.body, 1.0, rng, 2e-4))
    on_milk = milk_m > 0.005  # flakes landing in milk: softer, and the ceramic hardly rings
    return out + 0.0015 * (0.4 + fill) * np.where(on_milk, 0.5 * (0.3 * ceramic + 0.7 * flakes), ceramic)


def _handling(perf: Performance, c: dict[str, np.ndarray], rng: np.random.Generator) -> np.ndarray:
    """Objects moved about: the hand's rustle, milk sloshing, flakes rattling inside the cereal box."""
    n = len(c["milk_speed"])
    sloshing = np.clip(c["milk_accel"] - 0.5, 0.0, None) * (1.3 - perf.fill["milk"])  # more air, more slosh
    out = 0.0015 * signal.sosfilt(LOW_500, rng.standard_normal(n)) * sloshing
    particles, grain_hz = perf.objects["cereal"].grains
    free = 0.4 * particles * (1.0 - perf.fill["cereal"]) ** 1.5 + 2.0  # a fuller box leaves fewer free
    inside = phisem(np.clip(c["cereal_accel"] - 0.5, 0, None) / 10.0, free, 0.8 * grain_hz, rng)
    out += 0.002 * _colour(inside, ring(perf.objects["cereal"].body, 1.0, rng, 2e-4))
    for role, gain in (("milk", 0.01), ("cereal", 0.012), ("cup", 0.005)):
        noise = signal.sosfilt(LOW_400, rng.standard_normal(n)) * 3 + band_noise(n, 500.0, 2000.0, rng) * 0.3
        out += gain * c[f"{role}_speed"] * noise
    return out


def table_sound(perf: Performance, t_audio: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Everything made on the table, at audio sample times ``t_audio`` ``[N]`` (script clock, s)."""
    rate = (len(t_audio) - 1) / (t_audio[-1] - t_audio[0])
    t_control = np.arange(t_audio[0] - 0.05, t_audio[-1] + 0.05, 1 / CONTROL_HZ)
    c = {key: np.interp(t_audio, t_control, v) for key, v in _controls(perf, t_control).items()}
    out = _pouring(perf, c, rate, rng) + _handling(perf, c, rng)
    for event in perf.events:
        burst = event_sound(event.kind, event.duration_s, perf.objects[event.role], rng)
        add_at(out, int(round((event.start_s - t_audio[0]) * rate)), burst)
    return out


def _garbage_gaps(perf: Performance, margin_s: float = 0.4) -> list[tuple[float, float]]:
    """Intervals of at least a second that no labelled segment covers, ``margin_s`` from any segment."""
    gaps, time_s = [], 0.0
    for _, start, end in sorted(perf.segments, key=lambda s: s[1]):
        if start - margin_s - time_s >= 1.0:
            gaps.append((time_s, start - margin_s))
        time_s = max(time_s, end + margin_s)
    if perf.duration_s - time_s >= 1.0:
        gaps.append((time_s, perf.duration_s))
    return gaps


def _delayed(x: np.ndarray, source_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``x`` as the 4 capsules hear it from ``source_m`` (camera frame): fractional delays, 1/r gains."""
    mics = np.array([[x_m, 0.0, 0.0] for x_m in MIC_X_M])
    distance = np.linalg.norm(mics - source_m, axis=1)
    delay = (distance - distance.min()) / SOUND_SPEED_M_S
    padded = fft.next_fast_len(len(x) + 64, real=True)
    spectrum = fft.rfft(x, padded)
    freqs = fft.rfftfreq(padded, 1 / RATE_HZ)
    gain = distance.min() / distance * rng.normal(1.0, 0.04, len(mics))
    return np.stack(
        [
            g * fft.irfft(spectrum * np.exp(-2j * np.pi * freqs * d), padded)[: len(x)]
            for g, d in zip(gain, delay, strict=True)
        ],
        axis=1,
    )


def array_audio(
    perf: Performance, camera: Camera, t_audio: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """The 4-channel recording ``[N, 4]`` float32 in [-1, 1] at sample times ``t_audio`` (script clock)."""
    n = len(t_audio)
    table_m = camera.to_camera(perf.tracks["cup"].keys[0][1])
    out = _delayed(table_sound(perf, t_audio, rng), table_m, rng)
    room = np.zeros(n)
    gaps = _garbage_gaps(perf)
    count = int(rng.integers(0, 5)) if gaps else 0
    placed = [(gaps[int(rng.integers(len(gaps)))], room_event(rng)) for _ in range(count)]
    for gap in gaps[:1] + gaps[-1:]:  # the experimenter's cue to start, and to say it is done
        if rng.random() < 0.5:
            placed.append((gap, speech(rng.uniform(0.6, 1.8), rng.uniform(0.005, 0.015), rng)))
    for (start, end), sound in placed:
        at = rng.uniform(start, max(start, end - 0.5))
        i, stop = np.searchsorted(t_audio, [at, end])
        add_at(room, int(i), sound[: max(int(stop - i), 0)])
    far_m = np.array([rng.uniform(-2.5, 2.5), rng.uniform(-0.5, 0.5), rng.uniform(1.5, 4.0)])
    out += _delayed(room, far_m, rng)
    pink = signal.lfilter(PINK_B, PINK_A, rng.standard_normal(n)) * rng.uniform(0.002, 0.005)
    out += pink[:, None] + signal.lfilter(PINK_B, PINK_A, rng.standard_normal((n, 4)), axis=0) * 0.0015
    out += rng.normal(0.0, 4e-4, (n, 4))  # the capsules' and preamplifiers' own hiss
    return np.clip(out, -1.0, 1.0).astype(np.float32)
