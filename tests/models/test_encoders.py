"""Encoders: TT-GRU against GRU references, the vision wrapper's input handling, CNN shapes and dropout."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from torch.nn import functional as F

import mmnet.models.encoders
from mmnet.models.encoders import (
    TTGRU,
    AudioCNN,
    HapticCNN,
    VisionTTGRU,
    _SameConv2d,
    fft_correlate2d,
)

SMALL = {"in_factors": [2, 3, 4], "hidden_factors": [2, 2, 3], "ranks": [1, 3, 2, 1]}  # M = 24, H = 12


def _small_gru(**options) -> TTGRU:
    torch.manual_seed(0)
    gru = TTGRU(**SMALL, **options).double()
    with torch.no_grad():
        gru.input_map.bias.normal_(0, 0.3)
        gru.hidden_map.bias.normal_(0, 0.3)
    return gru


def _reference_states(gru: TTGRU, x: torch.Tensor) -> torch.Tensor:
    """The GRU equations (torch.nn.GRU's convention) with the materialised input matrix."""
    hidden = gru.hidden_size
    w_ih, b_ih = gru.input_map.full_matrix(), gru.input_map.bias
    w_hh, b_hh = gru.hidden_map.weight, gru.hidden_map.bias
    h = torch.zeros(x.shape[0], hidden, dtype=x.dtype)
    states = []
    for t in range(x.shape[1]):
        gi = x[:, t] @ w_ih + b_ih
        gh = h @ w_hh.T + b_hh
        r = torch.sigmoid(gi[:, :hidden] + gh[:, :hidden])
        z = torch.sigmoid(gi[:, hidden : 2 * hidden] + gh[:, hidden : 2 * hidden])
        n = torch.tanh(gi[:, 2 * hidden :] + r * gh[:, 2 * hidden :])
        h = (1 - z) * n + z * h
        states.append(h)
    return torch.stack(states, dim=1)


def test_ttgru_equals_the_gru_equations_with_its_materialised_matrix():
    gru = _small_gru()
    x = torch.randn(3, 7, 24, dtype=torch.float64)
    with torch.no_grad():
        expected = _reference_states(gru, x)
        torch.testing.assert_close(gru.sequence(x), expected, rtol=0, atol=1e-10)
        torch.testing.assert_close(gru(x), expected[:, -1], rtol=0, atol=1e-10)


def test_ttgru_equals_torch_gru_loaded_with_its_matrices():
    gru = _small_gru()
    peer = torch.nn.GRU(24, 12, batch_first=True).double()
    with torch.no_grad():
        peer.weight_ih_l0.copy_(gru.input_map.full_matrix().T)
        peer.bias_ih_l0.copy_(gru.input_map.bias)
        peer.weight_hh_l0.copy_(gru.hidden_map.weight)
        peer.bias_hh_l0.copy_(gru.hidden_map.bias)
        x = torch.randn(2, 5, 24, dtype=torch.float64)
        states, last = peer(x)
        torch.testing.assert_close(gru.sequence(x), states, rtol=0, atol=1e-10)
        torch.testing.assert_close(gru(x), last[0], rtol=0, atol=1e-10)


def test_ttgru_sequence_is_causal():
    gru = _small_gru()
    x = torch.randn(2, 6, 24, dtype=torch.float64)
    with torch.no_grad():
        full = gru.sequence(x)
        x_changed = x.clone()
        x_changed[:, 4:] = 100.0
        torch.testing.assert_close(gru.sequence(x_changed)[:, :4], full[:, :4], rtol=0, atol=1e-12)
        torch.testing.assert_close(gru.sequence(x[:, :3]), full[:, :3], rtol=0, atol=1e-12)


def test_ttgru_gradients_reach_every_parameter():
    gru = _small_gru()
    gru(torch.randn(2, 4, 24, dtype=torch.float64)).sum().backward()
    for name, p in gru.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_ttgru_dropout_acts_in_training_only():
    gru = _small_gru(dropout=0.5)
    x = torch.randn(4, 5, 24, dtype=torch.float64)
    gru.train()
    assert not torch.allclose(gru(x), gru(x))
    gru.eval()
    with torch.no_grad():
        torch.testing.assert_close(gru(x), gru(x), rtol=0, atol=0)
        torch.testing.assert_close(gru(x), _reference_states(gru, x)[:, -1], rtol=0, atol=1e-10)


def test_ttgru_truncated_gives_forward_of_every_cut_input():
    gru = _small_gru().eval()
    x = torch.randn(3, 7, 24, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    keeps = [1, 2, 4, 7, 4]
    expected = []
    for k in keeps:  # frames from k on replaced by the last kept one, as the anytime truncation does
        cut = torch.cat([x[:, :k], x[:, k - 1 : k].expand(-1, 7 - k, -1)], dim=1)
        expected.append(gru(cut))
    got = gru.truncated(x, keeps)
    assert got.shape == (len(keeps), 3, gru.hidden_size)
    torch.testing.assert_close(got, torch.stack(expected), atol=1e-12, rtol=0)
    assert not torch.allclose(got[0], got[3])  # the cuts differ
    with pytest.raises(ValueError, match=r"keeps must lie in \[1, 7\]"):
        gru.truncated(x, [0, 3])
    with pytest.raises(ValueError, match=r"keeps must lie in \[1, 7\]"):
        gru.truncated(x, [8])


@pytest.mark.parametrize("kernel", [(57, 6), (20, 5)])  # the audio and the haptic CNN's (odd, even rows)
def test_same_conv_truncated_gives_forward_of_every_cut_input(kernel):
    conv = _SameConv2d(2, 3, kernel).double().eval()
    x = torch.randn(2, 2, 70, 9, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    keeps = [1, 5, 30, 69, 70]
    with torch.no_grad():
        got = conv.truncated(x, keeps)
        for k, y in zip(keeps, got, strict=True):  # rows from k on zeroed, as the anytime truncation does
            cut = torch.cat([x[:, :, :k], torch.zeros_like(x[:, :, k:])], dim=2)
            torch.testing.assert_close(y, conv(cut), atol=1e-12, rtol=0)
    assert not torch.allclose(got[1], got[3])  # the cuts differ
    with pytest.raises(ValueError, match=r"keeps must lie in \[1, 70\]"):
        conv.truncated(x, [0])


@pytest.mark.parametrize(
    ("cnn_class", "shape", "keeps", "seed"),
    [(AudioCNN, (2, 60, 100), [10, 37, 100], 3), (HapticCNN, (7, 100), [1, 37, 100], 4)],
    ids=["audio", "haptic"],
)
def test_cnn_truncated_gives_forward_of_every_cut_input(cnn_class, shape, keeps, seed):
    cnn = cnn_class(shape).double().eval()
    x = torch.randn(3, *shape, dtype=torch.float64, generator=torch.Generator().manual_seed(seed))
    with torch.no_grad():
        expected = [cnn(torch.cat([x[..., :k], torch.zeros_like(x[..., k:])], dim=-1)) for k in keeps]
        got = cnn.truncated(x, keeps)
    assert got.shape == (len(keeps), 3, cnn.out_features)
    torch.testing.assert_close(got, torch.stack(expected), atol=1e-12, rtol=0)
    assert not torch.allclose(got[0], got[1])  # the cuts differ
    with pytest.raises(ValueError, match=r"keeps must lie in \[1, 100\]"):
        cnn.truncated(x, [0, 101])


def test_ttgru_rejects_a_wrong_input_width():
    with pytest.raises(ValueError, match=r"\[B, T >= 1, 24\]"):
        TTGRU(**SMALL)(torch.randn(2, 3, 25))


def _video(batch: int, frames: int, shape=(3, 90, 120), seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (batch, frames, *shape), dtype=torch.uint8, generator=g)


@pytest.fixture(scope="module")
def paper_vision() -> VisionTTGRU:
    """The paper's TT-GRU (built once: initialising its 1296 x 3888 recurrent matrix takes a second)."""
    torch.manual_seed(0)
    return VisionTTGRU(in_factors=[2, 90, 90, 2], hidden_factors=[6, 6, 6, 6], ranks=[1, 4, 4, 4, 1]).eval()


@pytest.mark.parametrize("frames", [20, 2])
def test_vision_ttgru_at_the_papers_shapes(paper_vision, frames):
    encoder = paper_vision
    assert encoder.out_features == 1296
    assert encoder.gru.input_map.num_parameters == 17472
    x = _video(2, frames)
    with torch.no_grad():
        states = encoder.sequence(x)
        summary = encoder(x)
    assert states.shape == (2, frames, 1296)
    assert summary.shape == (2, 1296)
    torch.testing.assert_close(summary, states[:, -1])
    assert torch.isfinite(states).all()


def test_vision_ttgru_factorises_the_frame_when_no_factors_are_given():
    encoder = VisionTTGRU(frame_shape=(3, 90, 120), hidden_factors=[4, 4, 4, 4])
    assert encoder.gru.input_map.in_factors == [12, 12, 15, 15]
    assert encoder.out_features == 256


def test_vision_ttgru_normalises_and_flattens_channels_last():
    mean, std = [0.2, 0.5, 0.7], [0.1, 0.2, 0.3]
    encoder = VisionTTGRU(frame_shape=(3, 4, 5), hidden_factors=[2, 3], ranks=[1, 2, 1], mean=mean, std=std)
    x = _video(2, 3, shape=(3, 4, 5))
    pixels = x.numpy().astype(np.float64) / 255.0
    expected = (pixels.transpose(0, 1, 3, 4, 2) - np.array(mean)) / np.array(std)  # [B, T, H, W, 3]
    got = encoder.frames(x).double().numpy()
    np.testing.assert_allclose(got, expected.reshape(2, 3, 60), rtol=1e-5, atol=1e-5)
    # bit for bit the float32 arithmetic of normalising channels-first, then reordering
    first = (
        x.float()
        .mul_((1.0 / (255.0 * encoder.std))[:, None, None])
        .sub_((encoder.mean / encoder.std)[:, None, None])
    )
    assert torch.equal(encoder.frames(x), first.permute(0, 1, 3, 4, 2).reshape(2, 3, 60))


@pytest.mark.parametrize(
    ("x", "message"),
    [
        (torch.zeros(2, 3, 3, 4, 5), "uint8"),
        (torch.zeros(2, 3, 3, 5, 4, dtype=torch.uint8), r"\[B, T, 3, 4, 5\]"),
        (torch.zeros(3, 3, 4, 5, dtype=torch.uint8), "uint8"),
    ],
)
def test_vision_ttgru_rejects_other_inputs(x, message):
    encoder = VisionTTGRU(frame_shape=(3, 4, 5), hidden_factors=[2, 3], ranks=[1, 2, 1])
    with pytest.raises(ValueError, match=message):
        encoder(x)


def test_vision_ttgru_checks_its_factors_and_stats():
    with pytest.raises(ValueError, match="multiply to 24"):
        VisionTTGRU(frame_shape=(3, 4, 5), in_factors=[2, 3, 4], hidden_factors=[2, 2, 2], ranks=[1, 2, 2, 1])
    with pytest.raises(ValueError, match="one value per channel"):
        VisionTTGRU(frame_shape=(3, 4, 5), hidden_factors=[2, 3], ranks=[1, 2, 1], mean=[0.5, 0.5])


@pytest.mark.parametrize(("steps", "flat"), [(100, 40 * 6 * 3), (60, 40 * 3 * 3), (10, 40 * 1 * 3)])
def test_audio_cnn_shapes(steps, flat):
    # flat: Keras 'valid' pooling, time 100 -> 25 -> 6, mel 60 -> 15 -> 3; windows shrink when short
    torch.manual_seed(0)
    encoder = AudioCNN(input_shape=(2, 60, steps))
    assert encoder.fc1.in_features == flat
    assert encoder.out_features == 256
    out = encoder(torch.randn(2, 2, 60, steps))
    assert out.shape == (2, 256)
    assert (out >= 0).all()


@pytest.mark.parametrize(("steps", "flat"), [(100, 64 * 19 * 2), (10, 64 * 1 * 2), (1, 64 * 1 * 2)])
def test_haptic_cnn_shapes(steps, flat):
    # flat: time 100 -> 46 -> 19 and joints 7 -> 4 -> 2 (10x1 windows, stride 2 on both axes)
    torch.manual_seed(0)
    encoder = HapticCNN(input_shape=(7, steps))
    assert encoder.fc.in_features == flat
    assert encoder.out_features == 1024
    assert encoder(torch.randn(2, 7, steps)).shape == (2, 1024)


def test_same_padding_matches_the_tensorflow_convention():
    # TF 'same' puts an even kernel's extra padding after the input, as torch's padding="same" does
    torch.manual_seed(0)
    encoder = AudioCNN(input_shape=(2, 60, 10))
    x = torch.randn(1, 2, 10, 60)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        expected = F.conv2d(x, encoder.conv1.weight, encoder.conv1.bias, padding="same")
    torch.testing.assert_close(encoder.conv1(x), expected)


@pytest.mark.parametrize(
    ("encoder", "shape"),
    [(AudioCNN((2, 60, 20), dropout=0.5), (3, 2, 60, 20)), (HapticCNN((7, 20), dropout=0.5), (3, 7, 20))],
)
def test_cnn_dropout_acts_in_training_only(encoder, shape):
    x = torch.randn(*shape)
    encoder.train()
    assert not torch.allclose(encoder(x), encoder(x))
    encoder.eval()
    with torch.no_grad():
        torch.testing.assert_close(encoder(x), encoder(x), rtol=0, atol=0)


@pytest.mark.parametrize(
    ("encoder", "x", "message"),
    [
        (AudioCNN((2, 60, 20)), torch.randn(2, 2, 60, 25), r"float \[B, 2, 60, 20\]"),
        (AudioCNN((2, 60, 20)), torch.randn(2, 60, 20), r"float \[B, 2, 60, 20\]"),
        (HapticCNN((7, 20)), torch.randn(2, 6, 20), r"float \[B, 7, 20\]"),
        (HapticCNN((7, 20)), torch.zeros(2, 7, 20, dtype=torch.int64), r"float \[B, 7, 20\]"),
    ],
)
def test_cnns_reject_inputs_of_another_shape(encoder, x, message):
    with pytest.raises(ValueError, match=message):
        encoder(x)


def test_cnn_gradients_reach_every_parameter():
    torch.manual_seed(0)
    for encoder, x in [
        (AudioCNN((2, 60, 10)), torch.randn(2, 2, 60, 10)),
        (HapticCNN((7, 10)), torch.randn(2, 7, 10)),
    ]:
        encoder(x).sum().backward()
        for name, p in encoder.named_parameters():
            assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_audio_cnn_trains_by_fft_and_channels_last_with_the_same_values_and_gradients():
    """The first convolution's FFT and the second's channels-last layout under autograd change float
    rounding only: outputs and every gradient agree with the direct convolution's; without gradients
    the direct convolution runs."""
    torch.manual_seed(0)
    encoder = AudioCNN((2, 60, 40)).double()
    x = torch.randn(3, 2, 60, 40, dtype=torch.float64)

    def outputs_and_gradients(ways: tuple[str, str]):
        for conv, way in zip((encoder.conv1, encoder.conv2), ways, strict=True):
            conv.with_grad = way
        encoder.zero_grad()
        y = encoder(x)
        (y * torch.linspace(-1, 1, y.shape[1], dtype=y.dtype)).sum().backward()
        return y.detach(), {n: p.grad.clone() for n, p in encoder.named_parameters()}

    assert (encoder.conv1.with_grad, encoder.conv2.with_grad) == ("fft", "channels_last")
    fast, fast_grads = outputs_and_gradients(("fft", "channels_last"))
    plain, plain_grads = outputs_and_gradients(("direct", "direct"))
    torch.testing.assert_close(fast, plain, rtol=1e-10, atol=1e-12)
    for name, grad in plain_grads.items():
        torch.testing.assert_close(fast_grads[name], grad, rtol=1e-10, atol=1e-12, msg=name)
    encoder.conv2.with_grad = "channels_last"
    y = encoder.conv1(encoder.image(x))
    assert encoder.conv2(y).is_contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        assert encoder.conv2(y).is_contiguous()


@pytest.mark.parametrize(
    ("batch", "channels", "size", "kernel"),
    [(2, 2, (61, 13), (57, 6)), (1, 3, (7, 5), (7, 5)), (3, 1, (10, 9), (1, 3)), (1, 2, (97, 11), (20, 2))],
)
def test_the_fft_correlation_is_the_direct_convolution(batch, channels, size, kernel):
    torch.manual_seed(0)
    x = torch.randn(batch, channels, *size, dtype=torch.float64)
    weight = torch.randn(4, channels, *kernel, dtype=torch.float64)
    bias = torch.randn(4, dtype=torch.float64)
    direct = F.conv2d(x, weight, bias)
    torch.testing.assert_close(fft_correlate2d(x, weight, bias), direct, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(fft_correlate2d(x, weight, None), F.conv2d(x, weight), rtol=1e-10, atol=1e-10)
    single = fft_correlate2d(x.float(), weight.float(), bias.float())
    torch.testing.assert_close(single, direct.float(), rtol=1e-4, atol=1e-4)


def test_the_first_audio_convolution_trains_by_fft_and_infers_directly(monkeypatch):
    calls = []

    def counted(*args):
        calls.append(torch.is_grad_enabled())
        return fft_correlate2d(*args)

    monkeypatch.setattr(mmnet.models.encoders, "fft_correlate2d", counted)
    encoder = AudioCNN((2, 60, 40))
    x = torch.randn(2, 2, 60, 40)
    encoder(x).sum().backward()
    assert calls == [True]  # the first convolution only, while autograd records
    with torch.no_grad():
        encoder(x)
    assert calls == [True]  # inference convolves directly


def test_an_unknown_convolution_way_is_refused():
    with pytest.raises(ValueError, match="with_grad='winograd'"):
        _SameConv2d(1, 1, (3, 3), with_grad="winograd")
