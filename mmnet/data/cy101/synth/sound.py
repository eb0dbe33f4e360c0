"""Sound of a behavior: modal impacts, rattling contents (PhISEM), liquid, friction, crackle, motors, room.

Signal models from shared/SYNTHESIS.md: an impact rings the object's modes, ``sum_k g_k exp(-d_k t)
sin(2 pi f_k t)`` with ``d_k = ln(1000) / T60_k``, excited by a half-sine force pulse whose spectrum
weights each mode; contents rattle by Cook's PhISEM particle model, coloured by the container's modes;
liquids slosh as motion-modulated low-passed noise with Minnaert bubbles (``f ~ 3.26 / R``).
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from mmnet.data.cy101.synth.motion import Motion
from mmnet.data.cy101.synth.objects import CONTENTS, LIQUIDS, ObjectProps
from mmnet.data.signals import add_at, half_sine_spectrum

AUDIO_RATE_HZ = 44100
LN1000 = np.log(1000.0)
MIC_NOISE_RMS = 0.0015


def _envelope(motion: Motion, values: np.ndarray, n: int, offset_s: float) -> np.ndarray:
    """Resample a timeline quantity to audio samples (the audio starts ``offset_s`` before the motion)."""
    t_audio = np.arange(n) / AUDIO_RATE_HZ - offset_s
    return np.interp(t_audio, motion.t, values, left=values[0], right=values[-1])


def modal_response(
    props: ObjectProps,
    speed: float,
    rng: np.random.Generator,
    strike_gains: np.ndarray,
) -> np.ndarray:
    """The object's ring after one impact at ``speed`` m/s: damped sinusoids weighted by the force pulse."""
    freqs = np.asarray(props.modes_hz) * (1.0 + rng.normal(0.0, 0.01, len(props.modes_hz)))
    decay = LN1000 / np.asarray(props.modes_t60_s)
    length = int(min(np.max(props.modes_t60_s), 0.4) * AUDIO_RATE_HZ) + 1
    t = np.arange(length) / AUDIO_RATE_HZ
    pulse_s = min(1e-3 * props.mass_kg, 2e-3) + 5e-5
    gains = np.asarray(props.modes_gain) * strike_gains * half_sine_spectrum(freqs, pulse_s)
    gains = gains * 10.0 ** (rng.normal(0.0, 2.0, len(gains)) / 20.0)
    amplitude = speed * np.sqrt(props.mass_kg + 0.05) * 40.0
    modes = np.exp(-decay[:, None] * t) * np.sin(
        2 * np.pi * freqs[:, None] * t + rng.uniform(0, 6.3, (len(freqs), 1))
    )
    return amplitude * (gains[:, None] * modes).sum(axis=0)


def container_ir(props: ObjectProps) -> np.ndarray:
    """A short impulse response of the container's modes, to colour what happens inside it."""
    t = np.arange(int(0.03 * AUDIO_RATE_HZ)) / AUDIO_RATE_HZ
    freqs, t60 = np.asarray(props.modes_hz), np.asarray(props.modes_t60_s)
    ir = (np.exp(-LN1000 / t60[:, None] * t) * np.sin(2 * np.pi * freqs[:, None] * t)).sum(axis=0)
    ir /= np.abs(ir).sum() + 1e-9
    ir[0] += 1.0  # the direct sound of the grains
    return ir


def phisem(props: ObjectProps, energy_in: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Cook's PhISEM particle model, vectorised with linear recursions.

    Args:
        energy_in: ``[N]`` energy injected per audio sample by the container's motion.
    """
    n_full, sound_decay, system_decay, freq, radius, gain = CONTENTS[props.contents]
    free = max(n_full * (1.0 - props.fill) ** 1.5, 2.0)  # a fuller container leaves fewer grains free
    sound_decay = sound_decay * (1.0 - 0.05 * props.fill)
    energy = signal.lfilter([1.0], [1.0, -system_decay], energy_in)
    collide = rng.random(len(energy_in)) < min(free / 1024.0, 1.0)
    per_hit = np.log(free) / np.log(4.0) * 40.0 / free
    level = signal.lfilter([1.0], [1.0, -sound_decay], collide * per_hit * energy)
    x = level * rng.standard_normal(len(energy_in))
    f = freq * (1.0 + rng.normal(0.0, 0.05))
    a1, a2 = -2.0 * radius * np.cos(2 * np.pi * f / AUDIO_RATE_HZ), radius**2
    grains = signal.lfilter([1.0, 0.0, -1.0], [1.0, a1, a2], x)
    return gain * 0.004 * signal.fftconvolve(grains, container_ir(props))[: len(energy_in)]


def liquid(props: ObjectProps, agitation: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Slosh (low-passed noise following the motion), Minnaert bubbles; ``agitation`` ``[N]`` in [0, ~1]."""
    n = len(agitation)
    sos = signal.butter(2, 500.0, "low", fs=AUDIO_RATE_HZ, output="sos")
    space = 1.0 - props.fill
    slosh = signal.sosfilt(sos, rng.standard_normal(n)) * agitation * 0.05 * (0.3 + space)
    rate = 60.0 * agitation * (0.2 + space)  # bubbles per second
    events = np.flatnonzero(rng.random(n) < rate / AUDIO_RATE_HZ)
    t = np.arange(int(0.03 * AUDIO_RATE_HZ)) / AUDIO_RATE_HZ
    for start in events[:400]:
        radius_m = rng.uniform(1e-3, 5e-3)
        f0 = 3.26 / radius_m
        phase = 2 * np.pi * f0 * (t + 0.5 * 0.1 * t**2 / 0.03)  # a slight upward chirp
        add_at(slosh, int(start), 0.01 * np.exp(-t / 0.008) * np.sin(phase))
    return slosh


def behavior_audio(
    motion: Motion,
    props: ObjectProps | None,
    duration_s: float,
    offset_s: float,
    motor_level: float,
    room_level: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Render the mono sound of one behavior, ``[round(duration_s * 44100)]`` float32."""
    n = int(round(duration_s * AUDIO_RATE_HZ))
    out = np.zeros(n)
    if props is not None:
        strike = rng.uniform(0.4, 1.0, len(props.modes_hz))  # where it is struck, for this trial
        for time_s, speed in motion.impacts:
            add_at(out, int((time_s + offset_s) * AUDIO_RATE_HZ), modal_response(props, speed, rng, strike))
        accel = np.linalg.norm(motion.accel, axis=1)
        if props.contents in CONTENTS:
            drive = np.clip(accel - 1.0, 0.0, None) * (motion.held + (motion.obj[:, 1] > 0))
            for time_s, speed in motion.impacts:
                drive[np.abs(motion.t - time_s) < 0.004] += 300.0 * speed
            out += phisem(props, _envelope(motion, drive, n, offset_s) * 1e-3, rng)
        elif props.contents in LIQUIDS:
            agitation = np.clip(accel / 20.0, 0.0, 1.5)
            out += liquid(props, _envelope(motion, agitation, n, offset_s), rng)
        crush = _envelope(motion, motion.deform_rate, n, offset_s) * props.brittleness
        crackles = np.flatnonzero(rng.random(n) < np.clip(crush * 10.0, 0, 0.01))
        for start in crackles[:60]:
            add_at(out, int(start), 0.2 * modal_response(props, rng.uniform(0.01, 0.05), rng, strike))
        slide = _envelope(motion, motion.slide_speed, n, offset_s)
        if slide.max() > 0:
            centre = float(np.clip(np.mean(props.modes_hz) * 0.3, 300.0, 8000.0))
            sos = signal.butter(2, [centre / 1.8, centre * 1.8], "band", fs=AUDIO_RATE_HZ, output="sos")
            scrape = props.friction * props.mass_kg * 9.81 * slide
            out += 0.01 * signal.sosfilt(sos, rng.standard_normal(n)) * scrape
    # motors whine at a pitch that follows joint speed, with broadband hiss
    load = _envelope(motion, motion.motor_load, n, offset_s)
    pitch = 180.0 + 900.0 * load
    phase = 2 * np.pi * np.cumsum(pitch) / AUDIO_RATE_HZ
    whine = sum(np.sin(k * phase) / k for k in (1, 2, 3))
    motor = motor_level * (0.2 + load) * (0.6 * whine + rng.standard_normal(n))
    room = room_level * signal.lfilter([1.0], [1.0, -0.97], rng.standard_normal(n)) * 0.2
    microphone = MIC_NOISE_RMS * rng.standard_normal(n)  # the capsule's and preamplifier's own hiss
    return (out + motor + room + microphone).astype(np.float32)
