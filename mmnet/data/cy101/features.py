"""Paper 002's pre-processing (Tatiya & Sinapov 2019, section III): fixed-length tensors per behavior.

- Video: as many equally spaced frames as the behavior's mean frame count, resized to 120x90, RGB uint8.
- Audio: log-mel spectrogram (librosa; 60 bands, FFT window 1024, hop 512) and its delta (librosa's
  default settings, a 9-frame Savitzky-Golay window with ``mode="interp"``, as the paper says; `delta`
  gives the rule for recordings of fewer than 9 frames) as a second channel, interpolated to 5 audio
  frames per video frame.
- Haptic: each joint's torque interpolated to 50 Hz over the behavior's duration, which gives 5 haptic
  frames per video frame at 10 fps.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import librosa
import numpy as np

from mmnet.data.blas import on_one_blas_thread
from mmnet.data.cy101.behaviors import VIDEO_RATE_HZ
from mmnet.data.cy101.layout import Recording, read_audio, read_frame, read_torques

FEATURE_VERSION = 4
"""Bump when a change of this module changes what it computes: the cache key includes it."""


@dataclass(frozen=True)
class ExplorationFeatures:
    """Settings of the exploration features; every field is part of the cache key.

    ``audio_rate_hz`` is the dataset's reference sample rate: a recording at another rate is resampled
    to it (soxr, high quality) before its spectrogram, so that every recording's mel bands lie on one
    frequency grid (CY101 records at 44.1 kHz).
    """

    video_width: int = 120
    video_height: int = 90
    n_mels: int = 60
    n_fft: int = 1024
    hop_length: int = 512
    audio_frames_per_video_frame: int = 5
    haptic_rate_hz: float = 50.0
    audio_rate_hz: float = 44100.0

    def lengths(self, n_video_frames: int) -> dict[str, int]:
        """Time steps per modality for a behavior of ``n_video_frames`` frames."""
        return {
            "vision": n_video_frames,
            "audio": n_video_frames * self.audio_frames_per_video_frame,
            "haptic": int(round(n_video_frames * self.haptic_rate_hz / VIDEO_RATE_HZ)),
        }

    def rates_hz(self) -> dict[str, float]:
        return {
            "vision": VIDEO_RATE_HZ,
            "audio": VIDEO_RATE_HZ * self.audio_frames_per_video_frame,
            "haptic": self.haptic_rate_hz,
        }

    def as_dict(self) -> dict:
        return asdict(self)


def equally_spaced(n_available: int, n_wanted: int) -> np.ndarray:
    """Indices of ``n_wanted`` equally spaced items of ``n_available`` (repeats when there are fewer)."""
    if n_available < 1:
        raise ValueError("no frames to choose from")
    return np.round(np.linspace(0, n_available - 1, n_wanted)).astype(np.int64)


def resample_last_axis(x: np.ndarray, n: int) -> np.ndarray:
    """Linearly interpolate ``x`` ``[..., T]`` to ``[..., n]`` samples spanning the same interval."""
    t_old = np.linspace(0.0, 1.0, x.shape[-1])
    t_new = np.linspace(0.0, 1.0, n)
    flat = x.reshape(-1, x.shape[-1])
    out = np.stack([np.interp(t_new, t_old, row) for row in flat])
    return out.reshape(*x.shape[:-1], n)


def resized(image: np.ndarray, settings: ExplorationFeatures) -> np.ndarray:
    """One RGB frame ``[H, W, 3]`` at the features' size, by area averaging."""
    return cv2.resize(image, (settings.video_width, settings.video_height), interpolation=cv2.INTER_AREA)


def channels_first(images: list[np.ndarray]) -> np.ndarray:
    """Frames ``[H, W, 3]`` stacked as the models read them: ``[N, 3, H, W]``, contiguous."""
    return np.ascontiguousarray(np.stack(images).transpose(0, 3, 1, 2))


def checked_images(images: np.ndarray, at_least: int = 1) -> np.ndarray:
    """``images`` as uint8 RGB ``[N, H, W, 3]``; raises ValueError for another type or shape, or fewer
    than ``at_least`` frames."""
    images = np.asarray(images)
    if images.dtype != np.uint8 or images.ndim != 4 or images.shape[-1] != 3 or len(images) < at_least:
        raise ValueError(
            f"frames must be uint8 RGB [N, H, W, 3] with N >= {at_least}, got {images.dtype} {images.shape}"
        )
    return images


def video(frames: tuple, n_frames: int, settings: ExplorationFeatures) -> np.ndarray:
    """``[n_frames, 3, H, W]`` uint8 RGB: equally spaced frames (JPEG paths), resized with area averaging."""
    size = (settings.video_width, settings.video_height)
    chosen = [frames[i] for i in equally_spaced(len(frames), n_frames)]
    return channels_first([resized(read_frame(p, size), settings) for p in chosen])


def video_from_images(images: np.ndarray, n_frames: int, settings: ExplorationFeatures) -> np.ndarray:
    """`video` of decoded frames: ``images`` uint8 RGB ``[N, H, W, 3]`` (N >= 1) -> ``[n_frames, 3, H', W']``.

    A JPEG at least twice the target size is decoded at half resolution on the way to `video`
    (`~mmnet.data.cy101.layout.read_frame`), so the two agree to the rounding of one pixel level, not to
    the bit.

    Raises:
        ValueError: for frames that are not uint8 ``[N, H, W, 3]``.
    """
    images = checked_images(images)
    return channels_first([resized(images[i], settings) for i in equally_spaced(len(images), n_frames)])


@on_one_blas_thread
def log_mel_delta(
    samples: np.ndarray, rate_hz: float, n_steps: int, settings: ExplorationFeatures
) -> np.ndarray:
    """``[2, n_mels, n_steps]`` float32: log-mel power in dB and its delta, resampled to ``n_steps``; the
    samples are first resampled from ``rate_hz`` to ``settings.audio_rate_hz`` when they differ."""
    if rate_hz != settings.audio_rate_hz:
        samples = librosa.resample(
            samples, orig_sr=rate_hz, target_sr=settings.audio_rate_hz, res_type="soxr_hq"
        )
        rate_hz = settings.audio_rate_hz
    mel = librosa.feature.melspectrogram(
        y=samples, sr=rate_hz, n_fft=settings.n_fft, hop_length=settings.hop_length, n_mels=settings.n_mels
    )
    log_mel = librosa.power_to_db(mel)
    return resample_last_axis(np.stack([log_mel, delta(log_mel)]), n_steps).astype(np.float32)


DELTA_WIDTH = 9
"""librosa's default delta window (frames)."""


def delta(log_mel: np.ndarray) -> np.ndarray:
    """The delta of ``[n_mels, T]`` over time with librosa's defaults (``width=9``, ``mode="interp"``).

    ``interp`` fits its window inside the recording, so it needs ``T >= width``: a recording of 3-8
    frames (35-93 ms at 44.1 kHz with a 512 hop) gets the widest odd window that fits (``T`` or ``T - 1``
    frames), still ``interp``; one of fewer than 3 frames has no slope to fit and gets zeros.
    """
    n = log_mel.shape[1]
    if n < 3:
        return np.zeros_like(log_mel)
    return librosa.feature.delta(log_mel, width=min(DELTA_WIDTH, n if n % 2 else n - 1), mode="interp")


def warm_up(settings: ExplorationFeatures) -> None:
    """Compile librosa's numba kernels once, so that forked feature workers do not each pay for it."""
    log_mel_delta(np.zeros(4 * settings.n_fft, np.float32), settings.audio_rate_hz, 4, settings)


def haptic(t_s: np.ndarray, torques: np.ndarray, n_steps: int) -> np.ndarray:
    """``[J, n_steps]`` float32: each joint's torque interpolated at equal steps over the recording."""
    grid = np.linspace(t_s[0], t_s[-1], n_steps)
    return np.stack([np.interp(grid, t_s, joint) for joint in torques.T]).astype(np.float32)


def extract(
    recording: Recording, modalities: tuple[str, ...], n_frames: int, settings: ExplorationFeatures
) -> dict[str, np.ndarray]:
    """All features of one recording; raises `mmnet.data.cy101.layout.InvalidFile` on unreadable input."""
    lengths = settings.lengths(n_frames)
    out = {}
    if "vision" in modalities:
        out["vision"] = video(recording.frames, n_frames, settings)
    if "audio" in modalities:
        samples, rate = read_audio(recording.audio)
        out["audio"] = log_mel_delta(samples, rate, lengths["audio"], settings)
    if "haptic" in modalities:
        t_s, torques = read_torques(recording.torques)
        out["haptic"] = haptic(t_s, torques, lengths["haptic"])
    return out
