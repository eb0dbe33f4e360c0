"""Paper 002's pre-processing: frames, log-mel + delta, haptic resampling; shapes and rates per behavior."""

from __future__ import annotations

import dataclasses

import librosa
import numpy as np
import pytest

from mmnet.data.cy101.behaviors import behavior
from mmnet.data.cy101.cache import FeatureCache
from mmnet.data.cy101.features import (
    ExplorationFeatures,
    delta,
    equally_spaced,
    haptic,
    log_mel_delta,
    resample_last_axis,
)
from mmnet.data.cy101.layout import read_cy101


def test_equally_spaced_frames():
    assert equally_spaced(10, 4).tolist() == [0, 3, 6, 9]
    assert equally_spaced(3, 5).tolist() == [0, 0, 1, 2, 2]
    with pytest.raises(ValueError, match="no frames"):
        equally_spaced(0, 3)


def test_delta_is_librosas_default_and_fits_short_recordings():
    rng = np.random.default_rng(0)
    long, short, tiny = rng.normal(size=(60, 40)), rng.normal(size=(60, 6)), rng.normal(size=(60, 2))
    np.testing.assert_array_equal(delta(long), librosa.feature.delta(long))  # width 9, mode "interp"
    np.testing.assert_array_equal(delta(short), librosa.feature.delta(short, width=5, mode="interp"))
    ramp = np.tile(np.arange(7.0), (3, 1))
    np.testing.assert_allclose(delta(ramp), np.ones((3, 7)), atol=1e-9)  # interp fits the edges too
    assert not delta(tiny).any()


def test_log_mel_peaks_at_the_tone_and_its_delta_is_flat():
    rate = 44100
    t = np.arange(rate * 2) / rate
    tone = (0.5 * np.sin(2 * np.pi * 1000.0 * t)).astype(np.float32)
    settings = ExplorationFeatures()
    x = log_mel_delta(tone, rate, 100, settings)
    assert x.shape == (2, 60, 100) and x.dtype == np.float32
    centres = librosa.mel_frequencies(n_mels=62, fmax=rate / 2)[1:-1]
    assert abs(centres[int(np.argmax(x[0, :, 50]))] - 1000.0) < 150.0
    assert np.abs(x[1, :, 10:90]).max() < 1.0  # a stationary tone has no change in dB


def test_haptic_resampling_is_linear_interpolation_over_the_recording():
    t_s = np.sort(np.random.default_rng(0).uniform(0, 2.0, 1000))
    t_s[0], t_s[-1] = 0.0, 2.0
    torques = np.stack([t_s * (j + 1) for j in range(7)], axis=1)
    out = haptic(t_s, torques, 100)
    assert out.shape == (7, 100)
    np.testing.assert_allclose(out[2], np.linspace(0, 2.0, 100) * 3, rtol=1e-5, atol=1e-5)


def test_resample_keeps_end_points():
    x = np.arange(12, dtype=float).reshape(2, 6)
    y = resample_last_axis(x, 11)
    assert y.shape == (2, 11)
    np.testing.assert_allclose(y[:, [0, -1]], x[:, [0, -1]])


@pytest.mark.parametrize(("name", "typical"), [("hold", 12), ("tap", 24), ("look", 2)])
def test_shapes_and_rates_per_behavior(tiny_root, tmp_path, name, typical):
    b = behavior(name)
    index = read_cy101(tiny_root, [b])
    features = FeatureCache(tmp_path, workers=1, progress=False).load("tiny", b, ExplorationFeatures(), index)
    n_frames = int(round(np.mean([len(r.frames) for r in index.recordings])))
    assert abs(n_frames - typical) <= 1
    assert features.arrays["vision"].shape == (15, n_frames, 3, 90, 120)
    assert features.arrays["vision"].dtype == np.uint8
    if name == "look":
        assert sorted(features.arrays) == ["vision"]
        return
    assert features.arrays["audio"].shape == (15, 2, 60, 5 * n_frames)
    assert features.arrays["haptic"].shape == (15, 7, 5 * n_frames)
    assert features.rates_hz == {"vision": 10.0, "audio": 50.0, "haptic": 50.0}
    assert np.isfinite(features.arrays["audio"]).all() and np.isfinite(features.arrays["haptic"]).all()


def test_a_recording_at_another_sample_rate_gets_the_same_mel_bands():
    settings = ExplorationFeatures()
    rng = np.random.default_rng(0)
    t = np.arange(int(2.0 * 44100)) / 44100
    # a chirp and a few partials over noise: energy in every mel band
    samples = (0.3 * np.sin(2 * np.pi * (200 * t + 2000 * t**2)) + 0.02 * rng.standard_normal(t.size)).astype(
        np.float32
    )
    at_48k = librosa.resample(samples, orig_sr=44100, target_sr=48000, res_type="soxr_hq")
    reference = log_mel_delta(samples, 44100.0, 50, settings)[0]
    resampled = log_mel_delta(at_48k, 48000.0, 50, settings)[0]
    unresampled = log_mel_delta(at_48k, 48000.0, 50, dataclasses.replace(settings, audio_rate_hz=48000.0))[0]
    assert np.abs(resampled - reference).mean() < 0.1  # dB
    assert np.abs(unresampled - reference).mean() > 5 * np.abs(resampled - reference).mean()
