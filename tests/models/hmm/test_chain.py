"""The chain forward against the general forward, at a dynamic range where the latter fails, and bad input."""

from __future__ import annotations

import pytest
import torch

from mmnet.models.hmm.chain import chain_forward
from mmnet.models.hmm.inference import forward


def _chain_model(states: int, seed: int = 0):
    """Random stay/advance probabilities of one chain, as chain inputs and as a dense transition matrix."""
    g = torch.Generator().manual_seed(seed)
    stay = torch.rand(states, dtype=torch.float64, generator=g) * 0.8 + 0.1
    stay[-1] = 1.0
    advance = torch.ones(states, dtype=torch.float64)
    advance[1:] = 1.0 - stay[:-1]
    trans = torch.diag(stay) + torch.diag(advance[1:], 1)
    return stay.log(), advance.log(), trans.log()


def _dense_chain_log_likelihood(log_trans, log_emission, lengths):
    """The same by the general forward, the last frame allowed in the last state only."""
    states = log_trans.shape[0]
    log_start = torch.full((states,), float("-inf"), dtype=log_trans.dtype)
    log_start[0] = 0.0
    ends_only = log_emission.clone()
    for b, n in enumerate(lengths.tolist()):
        ends_only[b, n - 1, :-1] = float("-inf")
    return forward(log_start, log_trans, ends_only, lengths)[1]


def test_matches_the_general_forward_in_float64():
    log_stay, log_advance, log_trans = _chain_model(5)
    log_emission = torch.randn(3, 12, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    lengths = torch.tensor([12, 9, 5])
    got = chain_forward(
        log_stay.expand(3, -1), log_advance.expand(3, -1), log_emission, lengths, torch.tensor([5, 5, 5])
    )
    torch.testing.assert_close(got, _dense_chain_log_likelihood(log_trans, log_emission, lengths))


def test_shorter_chains_in_a_batch_end_in_their_own_last_state():
    """Sequence 1 uses the first 2 of 4 chain states; the states after them never matter."""
    log_stay, log_advance, _ = _chain_model(4)
    stays = log_stay.expand(2, -1).clone()
    stays[1, 1] = 0.0  # its last state absorbs
    log_emission = torch.randn(2, 10, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    got = chain_forward(
        stays, log_advance.expand(2, -1), log_emission, torch.tensor([10, 8]), torch.tensor([4, 2])
    )
    short_trans = torch.diag(stays[1, :2].exp()) + torch.diag(log_advance[1:2].exp(), 1)
    expected = _dense_chain_log_likelihood(short_trans.log(), log_emission[1:, :8, :2], torch.tensor([8]))
    torch.testing.assert_close(got[1], expected[0])


def test_keeps_the_path_the_shifted_forward_drops_in_float32():
    """A dead-end state looks ~120 nats better than the path that must be taken to reach the chain's end."""
    log_stay, log_advance, log_trans = _chain_model(3)
    log_emission = torch.full((1, 6, 3), -1.0, dtype=torch.float64)
    log_emission[0, 1:5, 0] = 0.0  # staying in state 0 explains frames 1..4 best
    log_emission[0, 1:5, 1:] = -120.0  # the states the chain's end needs, further below than exp reaches
    lengths, chain = torch.tensor([6]), torch.tensor([3])
    exact = chain_forward(log_stay[None], log_advance[None], log_emission, lengths, chain)
    dense64 = _dense_chain_log_likelihood(log_trans, log_emission, lengths)
    torch.testing.assert_close(exact, dense64)
    got32 = chain_forward(
        log_stay[None].float(), log_advance[None].float(), log_emission.float(), lengths, chain
    )
    torch.testing.assert_close(got32, exact.float(), rtol=1e-5, atol=1e-3)
    dense32 = _dense_chain_log_likelihood(log_trans.float(), log_emission.float(), lengths)
    assert torch.isneginf(dense32).all()  # the reason the transcript loss does not use it


def test_gradients_are_finite_and_padding_gets_none():
    log_stay, log_advance, _ = _chain_model(3)
    log_emission = torch.randn(2, 7, 3, dtype=torch.float64, requires_grad=True)
    lengths = torch.tensor([7, 4])
    chain_forward(
        log_stay.expand(2, -1), log_advance.expand(2, -1), log_emission, lengths, torch.tensor([3, 3])
    ).sum().backward()
    assert torch.isfinite(log_emission.grad).all()
    assert bool((log_emission.grad[1, 4:] == 0).all())
    # each frame's posterior mass sums to 1 over the states
    torch.testing.assert_close(log_emission.grad[0].sum(-1), torch.ones(7, dtype=torch.float64))


def test_no_path_is_minus_infinity():
    log_stay, log_advance, _ = _chain_model(4)
    got = chain_forward(
        log_stay[None], log_advance[None], torch.zeros(1, 3, 4), torch.tensor([3]), torch.tensor([4])
    )
    assert torch.isneginf(got).all()


def test_bad_input_names_the_argument():
    log_stay, log_advance, _ = _chain_model(3)
    with pytest.raises(ValueError, match="log_stay"):
        chain_forward(
            log_stay[None, :2], log_advance[None], torch.zeros(1, 4, 3), torch.tensor([4]), torch.tensor([3])
        )
    with pytest.raises(ValueError, match="chain_lengths"):
        chain_forward(
            log_stay[None], log_advance[None], torch.zeros(1, 4, 3), torch.tensor([4]), torch.tensor([5])
        )
    with pytest.raises(ValueError, match="lengths"):
        chain_forward(
            log_stay[None], log_advance[None], torch.zeros(1, 4, 3), torch.tensor([0]), torch.tensor([3])
        )
