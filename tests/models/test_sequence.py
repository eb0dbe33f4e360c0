"""Sequence encoders: shapes, padding invariance, the masked mean, receptive fields and bad input."""

from __future__ import annotations

import pytest
import torch
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

from mmnet.models.sequence import (
    BiGRUEncoder,
    TemporalConvEncoder,
    check_lengths,
    frame_mask,
    reverse_valid,
)

LENGTHS = [7, 4, 1]


def _encoders():
    torch.manual_seed(0)
    return [
        BiGRUEncoder(5, hidden=6, layers=2, dropout=0.2),
        BiGRUEncoder(5, hidden=6, layers=1, dropout=0.0, bidirectional=False),
        TemporalConvEncoder(5, channels=8, layers=3, kernel=3, dropout=0.2),
    ]


def _padded(lengths=LENGTHS, features=5):
    """Random sequences padded with huge values (which must never reach a valid frame)."""
    torch.manual_seed(1)
    x = torch.full((len(lengths), max(lengths), features), 1e6, dtype=torch.float64)
    for b, length in enumerate(lengths):
        x[b, :length] = torch.randn(length, features, dtype=torch.float64)
    return x, torch.tensor(lengths)


@pytest.mark.parametrize("encoder", _encoders(), ids=["bigru", "gru", "tcn"])
def test_shapes_and_zero_padding(encoder):
    x, lengths = _padded()
    out = encoder.double().sequence(x, lengths)
    assert out.shape == (3, 7, encoder.out_features)
    assert encoder(x, lengths).shape == (3, encoder.out_features)
    assert bool((out[~frame_mask(lengths, 7)] == 0).all())


def test_out_features():
    assert BiGRUEncoder(39, hidden=16).out_features == 32
    assert BiGRUEncoder(39, hidden=16, bidirectional=False).out_features == 16
    assert TemporalConvEncoder(39, channels=24).out_features == 24


@pytest.mark.parametrize("encoder", _encoders(), ids=["bigru", "gru", "tcn"])
def test_padding_invariance(encoder):
    encoder.double().eval()
    x, lengths = _padded()
    with torch.no_grad():
        batched = encoder.sequence(x, lengths)
        pooled = encoder(x, lengths)
        for b, length in enumerate(LENGTHS):
            alone = encoder.sequence(x[b : b + 1, :length], torch.tensor([length]))
            torch.testing.assert_close(batched[b : b + 1, :length], alone, rtol=0, atol=1e-10)
            torch.testing.assert_close(pooled[b], alone[0].mean(dim=0), rtol=0, atol=1e-10)
        torch.testing.assert_close(encoder.sequence(x[:1]), encoder.sequence(x[:1], torch.tensor([7])))


@pytest.mark.parametrize("bidirectional", [True, False])
def test_bigru_matches_a_packed_torch_gru(bidirectional):
    """The peer: torch's stacked GRU over packed sequences, with the encoder's weights."""
    torch.manual_seed(0)
    encoder = BiGRUEncoder(5, hidden=6, layers=2, dropout=0.0, bidirectional=bidirectional).double().eval()
    peer = torch.nn.GRU(5, 6, 2, batch_first=True, bidirectional=bidirectional).double().eval()
    for layer, forward in enumerate(encoder.forward_layers):
        for name, weight in forward.named_parameters():
            getattr(peer, f"{name[:-3]}_l{layer}").data.copy_(weight)
    for layer, backward in enumerate(encoder.backward_layers):
        for name, weight in backward.named_parameters():
            getattr(peer, f"{name[:-3]}_l{layer}_reverse").data.copy_(weight)
    x, lengths = _padded()
    packed = pack_padded_sequence(x, lengths, batch_first=True, enforce_sorted=False)
    with torch.no_grad():
        reference, _ = pad_packed_sequence(peer(packed)[0], batch_first=True, total_length=x.shape[1])
        torch.testing.assert_close(encoder.sequence(x, lengths), reference, rtol=0, atol=1e-10)


def test_reverse_valid_reverses_each_sequence_in_place():
    x = torch.arange(8.0).reshape(2, 4, 1)
    out = reverse_valid(x, torch.tensor([4, 2]))
    assert out[:, :, 0].tolist() == [[3.0, 2.0, 1.0, 0.0], [5.0, 4.0, 6.0, 7.0]]
    assert torch.equal(reverse_valid(out, torch.tensor([4, 2])), x)


def test_tcn_is_centred_with_the_documented_receptive_field():
    torch.manual_seed(0)
    encoder = TemporalConvEncoder(2, channels=4, layers=2, kernel=3, dropout=0.0).double()  # field 7
    x = torch.randn(1, 15, 2, dtype=torch.float64)
    changed = x.clone()
    changed[0, 7] += 1.0
    with torch.no_grad():
        moved = (encoder.sequence(changed) - encoder.sequence(x)).abs().sum(dim=-1)[0] > 0
    assert moved.nonzero().flatten().tolist() == list(range(4, 11))


@pytest.mark.parametrize("encoder", _encoders(), ids=["bigru", "gru", "tcn"])
def test_gradients_reach_every_parameter(encoder):
    x, lengths = _padded()
    encoder.double()(x, lengths).sum().backward()
    assert all(p.grad is not None and bool(p.grad.abs().sum() > 0) for p in encoder.parameters())


@pytest.mark.parametrize(
    ("build", "match"),
    [
        (lambda: TemporalConvEncoder(3, kernel=4), "kernel"),
        (lambda: TemporalConvEncoder(3, layers=0), "layers"),
        (lambda: BiGRUEncoder(0), "in_features"),
        (lambda: BiGRUEncoder(3, hidden=2.5), "hidden"),
        (lambda: BiGRUEncoder(3, dropout=1.0), "dropout"),
    ],
)
def test_bad_construction(build, match):
    with pytest.raises(ValueError, match=match):
        build()


@pytest.mark.parametrize("encoder", _encoders(), ids=["bigru", "gru", "tcn"])
def test_bad_input(encoder):
    x, lengths = _padded()
    with pytest.raises(ValueError, match="x of shape"):
        encoder.sequence(x[..., :4], lengths)
    with pytest.raises(ValueError, match="lengths"):
        encoder.sequence(x, torch.tensor([8, 4, 1]))
    with pytest.raises(ValueError, match="lengths"):
        encoder.sequence(x, torch.tensor([7, 0, 1]))
    with pytest.raises(ValueError, match="lengths"):
        encoder.sequence(x, torch.tensor([7.0, 4.0, 1.0]))
    with pytest.raises(ValueError, match="lengths"):
        check_lengths(torch.tensor([7, 4]), 3, 7)
