"""Standardizer: chunked statistics equal numpy's over the whole, exactly so for one chunk."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mmnet.data.normalize import STD_FLOOR, Standardizer


def _chunks(x: np.ndarray, sizes: list[int]) -> list[np.ndarray]:
    """``x`` split along axis 0 into chunks of ``sizes`` rows."""
    assert sum(sizes) == len(x)
    return np.split(x, np.cumsum(sizes)[:-1])


def test_fit_over_chunks_of_n_c_t_equals_numpy_over_the_concatenation():
    rng = np.random.default_rng(0)
    # channels on very different scales and offsets
    x = (
        rng.normal(size=(23, 4, 17)) * np.array([1.0, 10.0, 0.1, 3.0])[:, None]
        + np.array([0.0, -50.0, 7.0, 1e3])[:, None]
    )
    chunks = _chunks(x, [1, 5, 9, 2, 6])
    s = Standardizer.fit(iter(chunks), axes=(0, 2))
    assert s.mean.shape == (4, 1) and s.std.shape == (4, 1)
    np.testing.assert_allclose(s.mean, x.mean(axis=(0, 2), keepdims=True)[0], rtol=1e-12)
    np.testing.assert_allclose(s.std, x.std(axis=(0, 2), keepdims=True)[0], rtol=1e-12)
    assert s.mean.dtype == np.float64 and s.std.dtype == np.float64


def test_fit_over_chunks_of_n_c_f_t_keeps_the_unreduced_axes():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(9, 2, 5, 11)) + rng.normal(size=(1, 2, 5, 1)) * 4
    s = Standardizer.fit(_chunks(x, [4, 3, 2]), axes=(0, 3))
    assert s.mean.shape == (2, 5, 1)
    np.testing.assert_allclose(s.mean, x.mean(axis=(0, 3), keepdims=True)[0], rtol=1e-12)
    np.testing.assert_allclose(s.std, x.std(axis=(0, 3), keepdims=True)[0], rtol=1e-12)


def test_fit_over_chunks_of_t_d_equals_numpy_over_the_concatenation():
    rng = np.random.default_rng(2)
    x = rng.normal(loc=np.arange(6) * 5.0, scale=np.arange(1, 7) * 0.5, size=(101, 6))
    chunks = _chunks(x, [30, 1, 40, 7, 23])
    s = Standardizer.fit(chunks, axes=(0,))
    assert s.mean.shape == (6,)
    np.testing.assert_allclose(s.mean, x.mean(0), rtol=1e-12)
    np.testing.assert_allclose(s.std, x.std(0), rtol=1e-12)
    # the default axes are (0,)
    d = Standardizer.fit(chunks)
    np.testing.assert_array_equal(d.mean, s.mean)
    np.testing.assert_array_equal(d.std, s.std)


def test_fit_accepts_a_generator_and_lists():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(20, 3))
    s = Standardizer.fit(c for c in _chunks(x, [10, 10]))
    np.testing.assert_allclose(s.mean, x.mean(0), rtol=1e-12)
    nested = Standardizer.fit([x[:10].tolist(), x[10:].tolist()])
    np.testing.assert_allclose(nested.std, x.std(0), rtol=1e-12)


def test_single_chunk_is_bit_identical_to_numpy_float64():
    rng = np.random.default_rng(4)
    x = rng.normal(loc=3.0, scale=2.0, size=(257, 9))
    s = Standardizer.fit([x])
    np.testing.assert_array_equal(s.mean, x.mean(0))
    np.testing.assert_array_equal(s.std, np.maximum(x.std(0), 1e-6))
    assert s.mean.dtype == np.float64 and s.std.dtype == np.float64


def test_single_chunk_is_bit_identical_to_numpy_float32():
    rng = np.random.default_rng(5)
    x = rng.normal(loc=-40.0, scale=12.0, size=(1001, 13)).astype(np.float32)
    s = Standardizer.fit([x], dtype=np.float32)
    assert s.mean.dtype == np.float32 and s.std.dtype == np.float32
    np.testing.assert_array_equal(s.mean, x.mean(0))
    np.testing.assert_array_equal(s.std, np.maximum(x.std(0), 1e-6))


def test_single_chunk_n_c_t_is_bit_identical_to_numpy():
    rng = np.random.default_rng(6)
    x = rng.normal(size=(7, 3, 50)) * 5 + 2
    s = Standardizer.fit([x], axes=(0, 2))
    np.testing.assert_array_equal(s.mean, x.mean(axis=(0, 2), keepdims=True)[0])
    np.testing.assert_array_equal(s.std, np.maximum(x.std(axis=(0, 2), keepdims=True)[0], 1e-6))


def _two_pass_reference(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-column mean and population std, each sum exactly rounded (math.fsum)."""
    mean = np.array([math.fsum(col) / len(col) for col in x.T])
    std = np.array(
        [math.sqrt(math.fsum((col - m) ** 2) / len(col)) for col, m in zip(x.T, mean, strict=True)]
    )
    return mean, std


def _naive_one_pass_std(x: np.ndarray) -> np.ndarray:
    """sqrt(E[x^2] - E[x]^2): what loses every digit at large offsets."""
    return np.sqrt(np.maximum(np.square(x).mean(0) - np.square(x.mean(0)), 0.0))


def test_large_offsets_lose_no_precision():
    rng = np.random.default_rng(7)
    noise_scale = np.array([1e-3, 1e-2, 1.0])
    x = 1e6 + rng.normal(size=(600, 3)) * noise_scale
    x[:, 1] += 5e6  # offsets differ between columns
    ref_mean, ref_std = _two_pass_reference(x)
    s = Standardizer.fit(_chunks(x, [1, 99, 200, 3, 297]))
    np.testing.assert_allclose(s.mean, ref_mean, rtol=1e-14)
    # Merging chunk means that are rounded to the offset's ulp (1.2e-10 at 1e6) costs ~1e-8 of the
    # 1e-3 column's std; a naive sum of squares loses all of it (and float32 arithmetic most of it).
    np.testing.assert_allclose(s.std, ref_std, rtol=1e-6)
    assert np.all(np.abs(_naive_one_pass_std(x)[:2] / ref_std[:2] - 1) > 1e-2)
    np.testing.assert_allclose(s.std, noise_scale, rtol=0.1)


def test_large_offsets_differing_between_chunks():
    rng = np.random.default_rng(8)
    x = 1e6 + rng.normal(size=(400, 2)) * 1e-3
    x[200:] += 2e-3  # the chunks' means differ by a little: the merge's delta term matters
    ref_mean, ref_std = _two_pass_reference(x)
    s = Standardizer.fit(_chunks(x, [200, 200]))
    np.testing.assert_allclose(s.mean, ref_mean, rtol=1e-14)
    np.testing.assert_allclose(s.std, ref_std, rtol=1e-6)


def test_decibel_offsets_keep_full_precision():
    """Log-mel in dB: offsets of about -80 with a spread of 1e-2 to 10, over many small chunks."""
    rng = np.random.default_rng(13)
    x = -80.0 + rng.normal(size=(1000, 4)) * np.array([1e-2, 0.1, 1.0, 10.0])
    ref_mean, ref_std = _two_pass_reference(x)
    s = Standardizer.fit(_chunks(x, [10] * 100))
    np.testing.assert_allclose(s.mean, ref_mean, rtol=1e-14)
    np.testing.assert_allclose(s.std, ref_std, rtol=1e-11)


def test_constant_columns_get_the_floor():
    x = np.column_stack([np.full(50, 3.25), np.arange(50.0), np.full(50, -1e6)])
    s = Standardizer.fit(_chunks(x, [20, 30]))
    assert STD_FLOOR == 1e-6
    assert s.std[0] == STD_FLOOR
    assert s.std[2] == STD_FLOOR
    np.testing.assert_allclose(s.std[1], np.arange(50.0).std(), rtol=1e-12)
    np.testing.assert_array_equal(s.mean[[0, 2]], [3.25, -1e6])
    assert np.all(np.isfinite(s(x)))


def _pixel_reference(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    y = x.astype(np.float64) / 255.0
    return y.mean(axis=(0, 1, 3, 4)), y.std(axis=(0, 1, 3, 4))


def test_fit_pixels_equals_numpy_per_channel_statistics():
    rng = np.random.default_rng(9)
    x = rng.integers(0, 256, size=(6, 4, 3, 8, 5), dtype=np.uint8)
    x[:, :, 1] //= 4  # the channels differ
    x[:, :, 2] = 255 - x[:, :, 2] // 8
    s = Standardizer.fit_pixels(_chunks(x, [1, 2, 3]))
    mean, std = _pixel_reference(x)
    assert s.mean.shape == (3,) and s.std.shape == (3,)
    np.testing.assert_allclose(s.mean, mean, rtol=1e-12)
    np.testing.assert_allclose(s.std, std, rtol=1e-9)
    assert np.all((s.mean >= 0) & (s.mean <= 1))


def test_fit_pixels_extremes_have_no_overflow():
    x = np.full((2, 3, 3, 4, 4), 255, dtype=np.uint8)  # 255**2 overflows uint8 squares
    x[1, :, 0] = 0
    s = Standardizer.fit_pixels([x])
    np.testing.assert_allclose(s.mean, [0.5, 1.0, 1.0], rtol=1e-12)
    np.testing.assert_allclose(s.std, [0.5, STD_FLOOR, STD_FLOOR], rtol=1e-9)


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((2, 3, 3, 4, 4), dtype=np.float32),
        np.zeros((2, 3, 3, 4, 4), dtype=np.uint16),
        np.zeros((2, 3, 4, 4), dtype=np.uint8),
        np.zeros((2, 3, 1, 4, 4), dtype=np.uint8),
        np.zeros((2, 3, 4, 4, 3), dtype=np.uint8),
    ],
)
def test_fit_pixels_rejects_other_dtypes_and_shapes(bad):
    good = np.zeros((1, 3, 3, 4, 4), dtype=np.uint8)
    with pytest.raises(ValueError, match="uint8"):
        Standardizer.fit_pixels([good, bad])


def test_fit_pixels_without_rows_raises():
    with pytest.raises(ValueError, match="no training rows"):
        Standardizer.fit_pixels([])
    with pytest.raises(ValueError, match="no training rows"):
        Standardizer.fit_pixels([np.zeros((0, 2, 3, 4, 4), dtype=np.uint8)])


def test_call_returns_float32_standardised_values():
    rng = np.random.default_rng(10)
    x = rng.normal(loc=[1.0, -2.0, 30.0], scale=[0.5, 2.0, 9.0], size=(200, 3))
    s = Standardizer.fit([x])
    y = s(x)
    assert y.dtype == np.float32 and y.shape == x.shape
    np.testing.assert_allclose(y, (x - x.mean(0)) / x.std(0), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(y.mean(0), 0.0, atol=1e-5)
    np.testing.assert_allclose(y.std(0), 1.0, rtol=1e-5)


def test_call_broadcasts_over_audio_examples():
    rng = np.random.default_rng(11)
    x = rng.normal(size=(5, 2, 3, 40)) * 7 - 60
    s = Standardizer.fit([x], axes=(0, 3))
    y = s(x[0])  # one example [2, F, T]
    assert y.dtype == np.float32 and y.shape == (2, 3, 40)
    z = s(x)
    np.testing.assert_allclose(z.mean(axis=(0, 3)), 0.0, atol=1e-5)
    np.testing.assert_allclose(z.std(axis=(0, 3)), 1.0, rtol=1e-5)


def test_columns_slices_the_last_axis():
    s = Standardizer(np.arange(6.0), np.arange(6.0) + 1)
    part = s.columns(slice(2, 5))
    np.testing.assert_array_equal(part.mean, [2.0, 3.0, 4.0])
    np.testing.assert_array_equal(part.std, [3.0, 4.0, 5.0])
    picked = s.columns([5, 0])
    np.testing.assert_array_equal(picked.mean, [5.0, 0.0])
    np.testing.assert_array_equal(picked.std, [6.0, 1.0])
    x = np.arange(12.0).reshape(2, 6)
    np.testing.assert_array_equal(part(x[:, 2:5]), s(x)[:, 2:5])


def test_columns_indexes_the_last_axis_of_stacked_statistics():
    s = Standardizer(np.arange(8.0).reshape(2, 4), np.arange(8.0).reshape(2, 4) + 10)
    part = s.columns(slice(1, 3))
    np.testing.assert_array_equal(part.mean, [[1.0, 2.0], [5.0, 6.0]])
    np.testing.assert_array_equal(part.std, [[11.0, 12.0], [15.0, 16.0]])
    assert s.columns([3]).mean.shape == (2, 1)


def test_as_dict_from_dict_round_trip():
    rng = np.random.default_rng(12)
    s = Standardizer.fit([rng.normal(size=(10, 2, 3, 4))], axes=(0, 3))
    d = s.as_dict()
    assert isinstance(d["mean"], list) and isinstance(d["std"], list)
    back = Standardizer.from_dict(d)
    assert back.mean.shape == s.mean.shape == (2, 3, 1)
    np.testing.assert_array_equal(back.mean, s.mean)
    np.testing.assert_array_equal(back.std, s.std)
    assert back.mean.dtype == np.float64


def test_no_chunks_raises():
    with pytest.raises(ValueError, match="no training rows"):
        Standardizer.fit([])
    with pytest.raises(ValueError, match="no training rows"):
        Standardizer.fit(iter([]), axes=(0, 2))


@pytest.mark.parametrize("axes", [(1,), (), (1, 2)])
def test_axes_without_row_axis_raise(axes):
    with pytest.raises(ValueError, match="axis 0"):
        Standardizer.fit([np.ones((4, 3, 2))], axes=axes)
