"""Signal pieces that more than one generator uses: minimum-jerk profiles and short sounds.

Models from shared/SYNTHESIS.md: a minimum-jerk move (Flash & Hogan) between two times; a bubble rings near
the Minnaert frequency ``3.26 / R`` with van den Doel's damping and a slight upward chirp; band noise is
white noise through a 2nd-order Butterworth band-pass; an impact's modes are weighted by the magnitude
spectrum of a half-sine force pulse.
"""

from __future__ import annotations

import numpy as np
from scipy import signal


def min_jerk(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """0 before t0, 1 after t1, the minimum-jerk profile between (times in seconds)."""
    s = np.clip((t - t0) / max(t1 - t0, 1e-6), 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def add_at(out: np.ndarray, start: int, burst: np.ndarray) -> None:
    """Add ``burst`` into ``out`` from sample ``start``, clipped to ``out``'s extent."""
    lo, hi = max(start, 0), min(len(out), start + len(burst))
    if lo < hi:
        out[lo:hi] += burst[lo - start : hi - start]


def band_noise(n: int, low_hz: float, high_hz: float, rng: np.random.Generator, rate_hz: float) -> np.ndarray:
    """``[n]`` samples at ``rate_hz`` of noise in a band (2nd-order Butterworth), about unit RMS."""
    sos = signal.butter(2, [low_hz, min(high_hz, 0.45 * rate_hz)], "band", fs=rate_hz, output="sos")
    return signal.sosfilt(sos, rng.standard_normal(n)) * np.sqrt(rate_hz / 2 / (high_hz - low_hz))


def bubble(radius_m: float, amplitude: float, rng: np.random.Generator, rate_hz: float) -> np.ndarray:
    """A bubble's ring: Minnaert ``f0 = 3.26 / R``, damping ``0.043 f0 + 0.0014 f0^1.5`` /s, chirp 0.1 d."""
    f0 = 3.26 / radius_m
    damping = 0.043 * f0 + 0.0014 * f0**1.5
    t = np.arange(int(5.0 / damping * rate_hz)) / rate_hz
    phase = 2 * np.pi * f0 * (t + 0.5 * 0.1 * damping * t**2) + rng.uniform(0, 2 * np.pi)
    return amplitude * np.exp(-damping * t) * np.sin(phase)


def half_sine_spectrum(freqs_hz: np.ndarray, pulse_s: float) -> np.ndarray:
    """Magnitude spectrum at ``freqs_hz`` of a half-sine force pulse of ``pulse_s`` (1 at DC, capped at 1)."""
    x = 2.0 * freqs_hz * pulse_s
    return np.minimum(np.abs(np.cos(np.pi * x / 2) / np.where(np.abs(1 - x**2) < 1e-6, 1e-6, 1 - x**2)), 1.0)
