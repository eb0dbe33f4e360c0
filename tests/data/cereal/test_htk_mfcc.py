"""HTK-style MFCCs against Kaldi's (torchaudio) and librosa's, and HTK's documented behaviour."""

from __future__ import annotations

import dataclasses
import time

import librosa
import numpy as np
import pytest
import torch
import torchaudio.compliance.kaldi as kaldi

from mmnet.data.cereal.htk_mfcc import (
    HTKMFCCSettings,
    cepstra,
    deltas,
    frame_starts,
    frame_times,
    htk_mfcc,
    log_mel_energies,
    mel,
    select,
)
from tests.settings import another_value

RATE = 16000
INTEGER_SHIFT = HTKMFCCSettings(shift_s=133 / RATE)
"""Kaldi's shift is a whole number of samples: compare with 133 samples instead of 133.33."""


def kaldi_options(shift_samples: int = 133) -> dict:
    """torchaudio.compliance.kaldi options that match HTK: no dither, no DC removal, Hamming, 0..Nyquist."""
    return {
        "sample_frequency": RATE,
        "frame_length": 25.0,
        "frame_shift": shift_samples * 1000 / RATE,
        "htk_compat": True,
        "window_type": "hamming",
        "preemphasis_coefficient": 0.97,
        "num_mel_bins": 26,
        "use_energy": False,
        "dither": 0.0,
        "remove_dc_offset": False,
        "low_freq": 0.0,
        "high_freq": 0.0,
        "snip_edges": True,
        "round_to_power_of_two": True,
    }


def kaldi_input(samples: np.ndarray) -> torch.Tensor:
    """Kaldi takes 16-bit sample values, as HTK does: ``[1, N]`` float64."""
    return torch.from_numpy(samples * 32768.0)[None]


@pytest.fixture(scope="module")
def audio() -> np.ndarray:
    """One second of coloured noise and a tone, float64 in [-1, 1]."""
    rng = np.random.default_rng(0)
    noise = np.convolve(rng.standard_normal(RATE), [0.5, 0.3, 0.2], mode="same")
    return 0.1 * noise + 0.3 * np.sin(2 * np.pi * 440 * np.arange(RATE) / RATE)


def test_power_spectrum_option_equals_kaldi_mfcc(audio):
    settings = HTKMFCCSettings(shift_s=133 / RATE, use_power=True)
    expected = kaldi.mfcc(kaldi_input(audio), num_ceps=13, cepstral_lifter=22.0, **kaldi_options()).numpy()
    ours = cepstra(log_mel_energies(audio, settings), settings)
    assert ours.shape == expected.shape == (118, 13)
    # Kaldi builds its DCT and lifter in float32: 1e-6 of the largest coefficient.
    np.testing.assert_allclose(ours, expected, rtol=0, atol=5e-6 * np.abs(expected).max())


def test_magnitude_spectrum_log_energies_equal_kaldi_fbank(audio):
    expected = kaldi.fbank(kaldi_input(audio), use_power=False, **kaldi_options()).numpy()
    # Kaldi's mel weights are float32: 1e-5 in log energy.
    np.testing.assert_allclose(log_mel_energies(audio, INTEGER_SHIFT), expected, rtol=0, atol=1e-5)


def test_fractional_shift_frames_start_at_rounded_multiples_of_133_33_samples(audio):
    every_sample = kaldi.fbank(kaldi_input(audio), use_power=False, **kaldi_options(shift_samples=1)).numpy()
    starts = np.floor(np.arange(118) * RATE / 120 + 0.5).astype(int)
    np.testing.assert_allclose(log_mel_energies(audio), every_sample[starts], rtol=0, atol=1e-5)


def test_filterbank_uses_the_magnitude_spectrum_by_default(audio):
    # Doubling the amplitude adds ln 2 to each log energy on magnitudes, ln 4 on powers.
    np.testing.assert_allclose(
        log_mel_energies(2 * audio) - log_mel_energies(audio), np.log(2.0), rtol=0, atol=1e-9
    )
    power = HTKMFCCSettings(use_power=True)
    np.testing.assert_allclose(
        log_mel_energies(2 * audio, power) - log_mel_energies(audio, power), np.log(4.0), rtol=0, atol=1e-9
    )


@pytest.mark.parametrize("channel", [6, 10, 15, 20, 25])
def test_a_tone_at_a_channel_centre_peaks_in_that_channel(channel):
    top = mel(RATE / 2)
    centre_hz = 700.0 * np.expm1(top * channel / 27 / 1127.0)
    tone = 0.5 * np.sin(2 * np.pi * centre_hz * np.arange(RATE // 4) / RATE)
    energies = log_mel_energies(tone)
    assert np.all(np.argmax(energies, axis=1) == channel - 1)


def test_silence_is_floored_at_one_so_every_coefficient_is_zero():
    np.testing.assert_array_equal(htk_mfcc(np.zeros(RATE)), 0.0)


def test_one_second_gives_118_frames_of_39_float32_coefficients(audio):
    features = htk_mfcc(audio)
    # T = floor((N - W) / S) + 1 = floor(15600 / 133.33) + 1 = 118, in exact arithmetic (in floating
    # point 15600 / (16000 / 120) is 116.99999999999999).
    assert features.shape == ((RATE - 400) * 120 // RATE + 1, 39) == (118, 39)
    assert features.dtype == np.float32


def test_frame_count_keeps_every_frame_that_fits():
    settings = HTKMFCCSettings()
    assert frame_starts(399, settings).size == 0
    assert frame_starts(400, settings).tolist() == [0]
    assert frame_starts(533, settings).tolist() == [0, 133]  # round(133.33) = 133 fits 533 samples
    assert frame_starts(RATE, settings)[-1] == RATE - 400
    with pytest.raises(ValueError, match="samples"):
        htk_mfcc(np.zeros(399))


def test_frame_times_are_centres_at_exactly_120_hz():
    times = frame_times(121, HTKMFCCSettings(), t0=2.0)
    assert times[0] == pytest.approx(2.0125)
    assert times[120] - times[0] == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.isin(np.round(np.diff(times) * RATE, 9), [133, 134]))


def test_static_coefficients_are_in_htk_order_with_c0_last(audio):
    static = htk_mfcc(audio)[:, :13]
    energies = log_mel_energies(audio)
    np.testing.assert_allclose(static[:, 12], np.sqrt(2 / 26) * energies.sum(axis=1), rtol=1e-6)


def test_deltas_equal_librosa_savitzky_golay_and_the_htk_formula(audio):
    features = htk_mfcc(audio).astype(np.float64)
    static, delta, delta_delta = features[:, :13], features[:, 13:26], features[:, 26:]
    expected = librosa.feature.delta(static, width=5, order=1, axis=0, mode="nearest")
    np.testing.assert_allclose(delta, expected, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(
        delta_delta, librosa.feature.delta(expected, width=5, axis=0, mode="nearest"), rtol=1e-5, atol=1e-5
    )
    t = 50
    by_hand = (static[t + 1] - static[t - 1] + 2 * (static[t + 2] - static[t - 2])) / 10
    np.testing.assert_allclose(deltas(static)[t], by_hand, rtol=1e-12)


def test_deltas_replicate_the_edge_frames():
    ramp = np.arange(5.0)[:, None]
    # First frame: (c1 - c0 + 2 (c2 - c0)) / 10 with c_{-1} = c_{-2} = c0.
    np.testing.assert_allclose(deltas(ramp)[:, 0], [0.5, 0.8, 1.0, 0.8, 0.5])


def test_select_takes_the_papers_first_n_coefficients(audio):
    features = htk_mfcc(audio)
    np.testing.assert_array_equal(select(features, 5), features[:, :5])
    with pytest.raises(ValueError, match="n"):
        select(features, 40)


def test_bad_settings_name_the_argument():
    with pytest.raises(ValueError, match="n_ceps"):
        HTKMFCCSettings(n_ceps=27)
    with pytest.raises(ValueError, match="preemphasis"):
        HTKMFCCSettings(preemphasis=1.0)


def test_a_minute_takes_well_under_a_second():
    samples = np.random.default_rng(1).standard_normal(60 * RATE) * 0.1
    start = time.perf_counter()
    features = htk_mfcc(samples)
    assert time.perf_counter() - start < 1.0
    assert features.shape == (7198, 39)  # floor(959600 / 133.33) + 1


@pytest.mark.parametrize("name", [f.name for f in dataclasses.fields(HTKMFCCSettings)])
def test_every_mfcc_setting_changed_alone_gets_its_own_cache_folder(tmp_path, name):
    from mmnet.data.cereal.features import CerealFeatureCache

    base = HTKMFCCSettings()
    changed = dataclasses.replace(base, **{name: another_value(getattr(base, name))})
    folder = CerealFeatureCache(tmp_path, tmp_path, 0, base).folder
    assert CerealFeatureCache(tmp_path, tmp_path, 0, changed).folder != folder
    assert CerealFeatureCache(tmp_path, tmp_path, 1, base).folder != folder  # the microphone channel too
