"""Audio features of the bottle-contents task (section 5.2 and 7.1 of the audio-visual sorting paper).

MFCCs for the Bi-GRU (:func:`bottle_mfcc`), as the paper gives them: a Hamming window of 30 ms every
15 ms and 21 coefficients per frame, at the clip's own sample rate. What it leaves open:

- FFT length: the next power of two not shorter than the window (2048 for 1440 samples at 48 kHz).
- Centred frames (``center=True``, librosa's zero padding of ``n_fft // 2`` samples at both ends), so
  frame ``t`` is centred on ``t * hop`` and a clip of ``N`` samples gives ``1 + N // hop`` frames: **401**
  for 6 s wherever 15 ms is a whole number of samples (8, 16, 32, 48 kHz; 400 at 44.1 kHz, where the hop
  rounds to 662 samples). Uncentred frames would give ``1 + (N - n_fft) // hop`` (398 at 48 kHz).
- librosa's MFCC otherwise: a power mel spectrogram of ``n_mels = 40`` Slaney filters from 0 Hz to
  Nyquist (librosa's 128 leave filters empty at 16 kHz), ``power_to_db`` (``top_db = 80``) and an
  orthonormal DCT-II.
- The noise threshold ("we also set a threshold to remove inevitable noise that is generated when the
  robot is running", no value given): optional and off by default. With ``noise_threshold_db`` set, the
  frames whose Hamming-windowed RMS level (:func:`frame_levels_db`, dB re full scale 1.0) is below it
  are removed from the sequence, so the robot's quiet running noise between content sounds does not
  reach the GRU; the kept frames stay in time order.

Log-mel patches for the VGGish baseline (:func:`log_mel_patches`), as the published VGGish front end
(``vggish_input.waveform_to_examples``) computes them: resample to 16 kHz, frames of 25 ms (400
samples) every 10 ms (160 samples), uncentred; periodic Hann window, 512-point FFT magnitude; 64 mel
bands from 125 to 7500 Hz with triangles in HTK mel ``1127 ln(1 + f / 700)`` and no weight on the DC bin;
``ln(mel + 0.01)``; non-overlapping patches of 96 frames (0.96 s), the frames after the last whole patch
dropped. A 6 s clip gives 598 frames and 6 patches (the last 22 frames dropped).
"""

from __future__ import annotations

from dataclasses import dataclass

import librosa
import numpy as np

from mmnet.data.blas import on_one_blas_thread

VGGISH_SAMPLE_RATE = 16000
"""Hz, VGGish's input rate."""
VGGISH_WINDOW = 400
"""Samples (25 ms at 16 kHz) per log-mel frame."""
VGGISH_HOP = 160
"""Samples (10 ms at 16 kHz) between log-mel frames."""
VGGISH_FFT = 512
"""FFT length of the log-mel frames."""
VGGISH_MELS = 64
"""Mel bands of a patch."""
VGGISH_MEL_RANGE_HZ = (125.0, 7500.0)
"""Lower and upper edge of the mel filterbank, Hz."""
VGGISH_LOG_OFFSET = 0.01
"""Added to the mel magnitudes before the natural log."""
VGGISH_PATCH_FRAMES = 96
"""Frames (0.96 s) per patch; patches do not overlap."""


@dataclass(frozen=True)
class BottleMFCCSettings:
    """MFCC analysis settings; the defaults are the paper's (see the module notes for the rest).

    Attributes:
        n_mfcc: Coefficients per frame.
        window_s: Hamming window length in seconds (rounded to whole samples).
        hop_s: Frame step in seconds (rounded to whole samples).
        n_mels: Mel filters before the DCT.
        center: Centre frame ``t`` on sample ``t * hop`` (zero padding at both ends).
        noise_threshold_db: Remove the frames whose windowed RMS level is below this, in dB re full scale;
            ``None`` keeps every frame.
    """

    n_mfcc: int = 21
    window_s: float = 0.030
    hop_s: float = 0.015
    n_mels: int = 40
    center: bool = True
    noise_threshold_db: float | None = None

    def __post_init__(self) -> None:
        if not 1 <= self.n_mfcc <= self.n_mels:
            raise ValueError(f"n_mfcc: must be in [1, n_mels={self.n_mels}], got {self.n_mfcc}")
        if not self.window_s > 0:
            raise ValueError(f"window_s: must be positive, got {self.window_s}")
        if not self.hop_s > 0:
            raise ValueError(f"hop_s: must be positive, got {self.hop_s}")
        if self.noise_threshold_db is not None and not np.isfinite(self.noise_threshold_db):
            raise ValueError(f"noise_threshold_db: must be finite or None, got {self.noise_threshold_db}")

    def frame_lengths(self, sample_rate: int) -> tuple[int, int, int]:
        """``(win_length, hop_length, n_fft)`` in samples at ``sample_rate`` Hz (960, 480, 1024 at 32 kHz).

        Raises:
            ValueError: ``sample_rate`` is not a positive integer or makes the window or hop under 1 sample.
        """
        if isinstance(sample_rate, bool) or int(sample_rate) != sample_rate or sample_rate <= 0:
            raise ValueError(f"sample_rate: must be a positive integer (Hz), got {sample_rate!r}")
        win, hop = int(round(self.window_s * sample_rate)), int(round(self.hop_s * sample_rate))
        if win < 2 or hop < 1:
            raise ValueError(f"sample_rate: {sample_rate} Hz gives a {win}-sample window, {hop}-sample hop")
        return win, hop, 1 << (win - 1).bit_length()

    def n_frames(self, n_samples: int, sample_rate: int) -> int:
        """MFCC frames of a clip of ``n_samples`` before any noise removal (401 for 6 s at 48 kHz)."""
        _, hop, n_fft = self.frame_lengths(sample_rate)
        if n_samples < n_fft:
            raise ValueError(f"n_samples: need at least n_fft = {n_fft} samples, got {n_samples}")
        return 1 + (n_samples if self.center else n_samples - n_fft) // hop


def _check_samples(samples: np.ndarray, minimum: int) -> np.ndarray:
    samples = np.asarray(samples)
    if samples.ndim != 1 or not np.issubdtype(samples.dtype, np.floating):
        raise ValueError(f"samples: expected a 1-D float array, got {samples.dtype} {samples.shape}")
    if samples.shape[0] < minimum:
        raise ValueError(f"samples: need at least {minimum} samples, got {samples.shape[0]}")
    if not np.isfinite(samples).all():
        raise ValueError("samples: contains NaN or infinite values")
    return samples


def frame_levels_db(
    samples: np.ndarray, sample_rate: int, settings: BottleMFCCSettings = BottleMFCCSettings()
) -> np.ndarray:
    """RMS level of each MFCC frame, Hamming-weighted, in dB re full scale 1.0, ``[T]`` float32.

    Frame ``t`` holds the same samples and window as MFCC frame ``t`` of :func:`bottle_mfcc` (before
    noise removal): level ``20 log10(sqrt(sum (w x)^2 / sum w^2))``, floored at -200 dB. A full-scale
    sine is at -3 dB.

    Args:
        samples: Mono audio ``[N]``, float in [-1, 1], at least ``n_fft`` samples long.
        sample_rate: Hz.
        settings: Analysis settings.
    """
    win, hop, n_fft = settings.frame_lengths(sample_rate)
    y = _check_samples(samples, n_fft).astype(np.float64)
    if settings.center:
        y = np.pad(y, n_fft // 2)
    frames = librosa.util.frame(y, frame_length=n_fft, hop_length=hop)
    window = librosa.util.pad_center(librosa.filters.get_window("hamming", win), size=n_fft)
    power = (window[:, None] ** 2 * frames**2).sum(axis=0) / (window**2).sum()
    return (10.0 * np.log10(np.maximum(power, 1e-20))).astype(np.float32)


@on_one_blas_thread
def bottle_mfcc(
    samples: np.ndarray, sample_rate: int, settings: BottleMFCCSettings = BottleMFCCSettings()
) -> np.ndarray:
    """MFCC frames of one clip, ``[T, n_mfcc]`` float32 (``[401, 21]`` for 6 s at 48 kHz by default).

    Args:
        samples: Mono audio ``[N]``, float in [-1, 1], at least ``n_fft`` samples long.
        sample_rate: Hz, the clip's own rate.
        settings: Analysis settings.

    Returns:
        One row per frame, ``T = settings.n_frames(N, sample_rate)``; with ``noise_threshold_db`` set,
        only the frames at or above it (possibly none), in time order.

    Raises:
        ValueError: ``samples`` is not a finite 1-D float array of at least ``n_fft`` samples, or
            ``sample_rate`` is not a positive integer.
    """
    win, hop, n_fft = settings.frame_lengths(sample_rate)
    y = _check_samples(samples, n_fft)
    mfcc = librosa.feature.mfcc(
        y=y.astype(np.float32),
        sr=sample_rate,
        n_mfcc=settings.n_mfcc,
        n_fft=n_fft,
        hop_length=hop,
        win_length=win,
        window="hamming",
        center=settings.center,
        n_mels=settings.n_mels,
    ).T.astype(np.float32)
    if settings.noise_threshold_db is None:
        return mfcc
    return mfcc[frame_levels_db(y, sample_rate, settings) >= settings.noise_threshold_db]


def _hz_to_htk_mel(hz: np.ndarray | float) -> np.ndarray:
    return 1127.0 * np.log1p(np.asarray(hz, dtype=np.float64) / 700.0)


def vggish_mel_matrix() -> np.ndarray:
    """VGGish's mel weights, ``[VGGISH_FFT // 2 + 1, VGGISH_MELS]`` = ``[257, 64]`` float64.

    Band ``i`` is a unit-peak triangle in HTK mel between edges ``i`` and ``i + 2`` of 66 edges equally
    spaced in mel from 125 to 7500 Hz, evaluated at each FFT bin's mel value; the DC bin gets no weight.
    """
    bins_mel = _hz_to_htk_mel(np.linspace(0.0, VGGISH_SAMPLE_RATE / 2, VGGISH_FFT // 2 + 1))[:, None]
    edges = np.linspace(*_hz_to_htk_mel(VGGISH_MEL_RANGE_HZ), VGGISH_MELS + 2)
    lower, centre, upper = edges[:-2], edges[1:-1], edges[2:]
    weights = np.maximum(
        0.0, np.minimum((bins_mel - lower) / (centre - lower), (upper - bins_mel) / (upper - centre))
    )
    weights[0] = 0.0
    return weights


def log_mel_patches(samples: np.ndarray, sample_rate: int) -> np.ndarray:
    """VGGish input patches of one clip, ``[P, 96, 64]`` float32 (frames x mel bands; 6 for 6 s).

    Args:
        samples: Mono audio ``[N]``, float in [-1, 1], at least one patch (0.975 s) long at 16 kHz.
        sample_rate: Hz; other rates than 16 kHz are resampled with ``librosa.resample`` (soxr).

    Returns:
        ``P = F // 96`` patches of ``F = 1 + (N16 - 400) // 160`` log-mel frames (``N16`` samples at
        16 kHz); the ``F mod 96`` frames after the last whole patch are dropped.

    Raises:
        ValueError: ``samples`` is not a finite 1-D float array, is shorter than one patch, or
            ``sample_rate`` is not a positive integer.
    """
    if isinstance(sample_rate, bool) or int(sample_rate) != sample_rate or sample_rate <= 0:
        raise ValueError(f"sample_rate: must be a positive integer (Hz), got {sample_rate!r}")
    y = _check_samples(samples, 1).astype(np.float64)
    if sample_rate != VGGISH_SAMPLE_RATE:
        y = librosa.resample(y, orig_sr=int(sample_rate), target_sr=VGGISH_SAMPLE_RATE)
    minimum = VGGISH_WINDOW + (VGGISH_PATCH_FRAMES - 1) * VGGISH_HOP
    if y.shape[0] < minimum:
        raise ValueError(
            f"samples: need at least one 0.96 s patch ({minimum} samples at 16 kHz), got {y.shape[0]}"
        )
    frames = librosa.util.frame(y, frame_length=VGGISH_WINDOW, hop_length=VGGISH_HOP, axis=0)
    hann = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(VGGISH_WINDOW) / VGGISH_WINDOW)
    magnitude = np.abs(np.fft.rfft(frames * hann, n=VGGISH_FFT, axis=1))
    log_mel = np.log(magnitude @ vggish_mel_matrix() + VGGISH_LOG_OFFSET)
    n_patches = log_mel.shape[0] // VGGISH_PATCH_FRAMES
    patches = log_mel[: n_patches * VGGISH_PATCH_FRAMES].reshape(n_patches, VGGISH_PATCH_FRAMES, VGGISH_MELS)
    return patches.astype(np.float32)
