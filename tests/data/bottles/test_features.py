"""Bottle-contents features: MFCC frames (counts, librosa agreement, noise removal) and VGGish patches."""

from __future__ import annotations

import dataclasses

import librosa
import numpy as np
import pytest

from mmnet.data.bottles.features import (
    VGGISH_MEL_RANGE_HZ,
    BottleMFCCSettings,
    bottle_mfcc,
    frame_levels_db,
    log_mel_patches,
    vggish_mel_matrix,
)
from mmnet.data.bottles.prepare import feature_cache_path
from tests.settings import another_value

RATE = 16000


def _noise(seconds: float, rate: int = RATE, scale: float = 0.1, seed: int = 0) -> np.ndarray:
    return (scale * np.random.default_rng(seed).standard_normal(int(seconds * rate))).astype(np.float32)


def _tone(hz: float, seconds: float, rate: int = RATE, amplitude: float = 0.5) -> np.ndarray:
    return (amplitude * np.sin(2 * np.pi * hz * np.arange(int(seconds * rate)) / rate)).astype(np.float32)


@pytest.mark.parametrize(("rate", "frames"), [(16000, 401), (48000, 401), (44100, 400)])
def test_six_seconds_give_the_stated_frames_of_21_coefficients(rate, frames):
    mfcc = bottle_mfcc(_noise(6.0, rate), rate)
    assert mfcc.shape == (frames, 21)
    assert mfcc.dtype == np.float32
    assert BottleMFCCSettings().n_frames(6 * rate, rate) == frames


def test_frame_lengths_follow_the_paper_and_the_next_power_of_two():
    settings = BottleMFCCSettings()
    assert settings.frame_lengths(16000) == (480, 240, 512)
    assert settings.frame_lengths(48000) == (1440, 720, 2048)
    uncentred = BottleMFCCSettings(center=False)
    assert bottle_mfcc(_noise(6.0), RATE, uncentred).shape == (398, 21)
    assert uncentred.n_frames(6 * RATE, RATE) == 398


@pytest.mark.parametrize("center", [True, False])
def test_agrees_with_a_direct_librosa_call(center):
    y = _noise(2.0) + _tone(700.0, 2.0)
    direct = librosa.feature.mfcc(
        y=y,
        sr=RATE,
        n_mfcc=21,
        n_fft=512,
        hop_length=240,
        win_length=480,
        window="hamming",
        center=center,
        n_mels=40,
    ).T
    np.testing.assert_allclose(
        bottle_mfcc(y, RATE, BottleMFCCSettings(center=center)), direct, rtol=0, atol=1e-4
    )


@pytest.mark.parametrize("center", [True, False])
def test_frame_levels_align_with_the_mfcc_frames(center):
    settings = BottleMFCCSettings(center=center)
    y = np.concatenate([np.zeros(RATE, np.float32), _tone(500.0, 1.0, amplitude=1.0)])
    levels = frame_levels_db(y, RATE, settings)
    assert levels.shape == (bottle_mfcc(y, RATE, settings).shape[0],)
    _, hop, n_fft = settings.frame_lengths(RATE)
    first = np.arange(levels.size) * hop - (n_fft // 2 if center else 0)
    silent, loud = first + n_fft <= RATE, (first >= RATE) & (first + n_fft <= y.size)
    assert (levels[silent] < -150).all()
    np.testing.assert_allclose(levels[loud], 20 * np.log10(np.sqrt(0.5)), atol=0.1)  # full-scale sine


def test_noise_threshold_removes_the_quiet_frames():
    y = np.concatenate([_noise(1.0, scale=1e-4), _noise(1.0, scale=0.1, seed=1)])
    gated = BottleMFCCSettings(noise_threshold_db=-50.0)
    kept = frame_levels_db(y, RATE, gated) >= -50.0
    assert 0 < kept.sum() < kept.size
    np.testing.assert_array_equal(bottle_mfcc(y, RATE, gated), bottle_mfcc(y, RATE)[kept])
    assert bottle_mfcc(y, RATE, BottleMFCCSettings(noise_threshold_db=10.0)).shape == (0, 21)


def test_log_mel_patches_of_six_seconds():
    patches = log_mel_patches(_noise(6.0, 48000), 48000)  # resampled to 16 kHz: 598 frames, 22 dropped
    assert patches.shape == (6, 96, 64)
    assert patches.dtype == np.float32
    assert log_mel_patches(_noise(6.0), RATE).shape == (6, 96, 64)
    assert log_mel_patches(_noise(0.975), RATE).shape == (1, 96, 64)  # 400 + 95 * 160 samples
    np.testing.assert_array_equal(log_mel_patches(_noise(6.0), RATE)[:2], log_mel_patches(_noise(2.0), RATE))


def test_log_mel_patches_follow_the_vggish_front_end():
    assert np.min(log_mel_patches(np.zeros(RATE, np.float32), RATE)) == pytest.approx(np.log(0.01))
    weights = vggish_mel_matrix()
    assert weights.shape == (257, 64)
    assert (weights[0] == 0).all()
    hz = np.linspace(0, 8000, 257)
    assert hz[weights.any(axis=1)].min() > VGGISH_MEL_RANGE_HZ[0]
    assert hz[weights.any(axis=1)].max() < VGGISH_MEL_RANGE_HZ[1]
    centres = hz[weights.argmax(axis=0)]
    assert (np.diff(centres) >= 0).all()
    band = log_mel_patches(_tone(1000.0, 1.0), RATE)[0].mean(axis=0).argmax()
    assert band == np.abs(centres - 1000.0).argmin()


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: bottle_mfcc(np.zeros((2, 9000), np.float32), RATE), "samples"),
        (lambda: bottle_mfcc(np.zeros(100, np.float32), RATE), "samples"),
        (lambda: bottle_mfcc(np.full(9000, np.nan, np.float32), RATE), "samples"),
        (lambda: bottle_mfcc(np.zeros(9000, np.int16), RATE), "samples"),
        (lambda: bottle_mfcc(np.zeros(9000, np.float32), 0), "sample_rate"),
        (lambda: BottleMFCCSettings(n_mfcc=41), "n_mfcc"),
        (lambda: BottleMFCCSettings(hop_s=0.0), "hop_s"),
        (lambda: BottleMFCCSettings(noise_threshold_db=float("nan")), "noise_threshold_db"),
        (lambda: BottleMFCCSettings().n_frames(100, RATE), "n_samples"),
        (lambda: log_mel_patches(_noise(0.9), RATE), "samples"),
        (lambda: log_mel_patches(_noise(1.0), 16000.5), "sample_rate"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


@pytest.mark.parametrize("name", [f.name for f in dataclasses.fields(BottleMFCCSettings)])
def test_every_mfcc_setting_changed_alone_gets_its_own_cache_file(tmp_path, name):
    base = BottleMFCCSettings()
    changed = dataclasses.replace(base, **{name: another_value(getattr(base, name))})
    assert feature_cache_path(tmp_path, tmp_path, changed) != feature_cache_path(tmp_path, tmp_path, base)
