"""Neural HMM head: emissions, both losses against hand computations, padding invariance, Viterbi decoding
(free loop and a grammar composite), bad input, and training smokes under both supervisions."""

from __future__ import annotations

import math

import pytest
import torch

from mmnet.models.heads import HMMHead, transcript_from_frames
from mmnet.models.hmm.topology import Network
from mmnet.models.sequence import BiGRUEncoder
from tests.models.heads.test_ctc import frame_accuracy, one_thread, toy_batch

EXIT = 0.2


def _identity_head(n_labels: int, states: int) -> HMMHead:
    """A head whose inputs are its state scores (so hand-built log posteriors pass through unchanged)."""
    head = HMMHead(n_labels * states, n_labels, states, exit_prob=EXIT).double()
    with torch.no_grad():
        head.linear.weight.copy_(torch.eye(n_labels * states))
        head.linear.bias.zero_()
    return head


def _clear_features(frames: torch.Tensor, n_labels: int, states: int, margin: float = 4.0) -> torch.Tensor:
    """Scores ``[B, T, L * S]`` with every state of a frame's label ``margin`` above the others."""
    scores = torch.zeros(*frames.shape, n_labels * states, dtype=torch.float64)
    state_label = torch.arange(n_labels * states) // states
    return scores.masked_fill(state_label == frames.clamp(min=0)[..., None], margin)


def test_emissions_are_label_major_log_posteriors():
    head = HMMHead(5, 3, 2)
    log_emission = head.log_emission(torch.randn(2, 4, 5))
    assert log_emission.shape == (2, 4, 6)
    torch.testing.assert_close(log_emission.exp().sum(-1), torch.ones(2, 4))
    assert head.free_loop.state_label.tolist() == [0, 0, 1, 1, 2, 2]


def test_frame_supervised_loss_by_hand():
    """Two labels of one state each: the labelling fixes the path, log p is a sum of its terms."""
    head = _identity_head(2, 1)
    scores = torch.tensor([[[0.5, -0.3], [1.0, 0.2], [-0.4, 0.9]]], dtype=torch.float64)
    post = scores[0].log_softmax(-1)
    stay, switch = math.log(1 - EXIT + EXIT / 2), math.log(EXIT / 2)  # exit spread over both labels
    log_p = math.log(0.5) + post[0, 0] + stay + post[1, 0] + switch + post[2, 1]
    loss = head.loss(scores, frame_labels=torch.tensor([[0, 0, 1]]))
    torch.testing.assert_close(loss, -log_p / 3)


def test_single_label_single_state_costs_nothing():
    head = HMMHead(3, 1, 1)
    loss = head.loss(
        torch.randn(2, 5, 3), torch.tensor([5, 2]), frame_labels=torch.zeros(2, 5, dtype=torch.long)
    )
    torch.testing.assert_close(loss, torch.tensor(0.0), atol=1e-6, rtol=0)


def test_transcript_loss_by_hand_in_a_padded_batch():
    """Chains [0, 1] over 3 frames (two paths) and [1] over 2 frames (padded), one state per label."""
    head = _identity_head(2, 1)
    scores = torch.randn(2, 3, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    p = scores.softmax(-1)
    first = p[0, 0, 0] * p[0, 2, 1] * (p[0, 1, 0] * (1 - EXIT) * EXIT + EXIT * p[0, 1, 1])
    second = p[1, 0, 1] * p[1, 1, 1]
    expected = -(first.log() + second.log()) / 5
    loss = head.loss(scores, torch.tensor([3, 2]), transcripts=[[0, 1], torch.tensor([1, 1])])
    torch.testing.assert_close(loss, expected)


def test_losses_are_finite_and_differentiable():
    torch.manual_seed(0)
    head = HMMHead(4, 3, 2)
    features = torch.randn(2, 9, 4, requires_grad=True)
    lengths = torch.tensor([9, 7])
    frames = torch.tensor([[0] * 3 + [2] * 4 + [1] * 2, [1] * 2 + [0] * 5 + [-1] * 2])
    for supervision in ({"frame_labels": frames}, {"transcripts": [[0, 2, 1], [1, 0]]}):
        features.grad = head.linear.weight.grad = None
        loss = head.loss(features, lengths, **supervision)
        assert math.isfinite(loss.item()) and loss.item() > 0
        loss.backward()
        assert bool(features.grad[0].abs().sum() > 0) and bool(features.grad[1, :7].abs().sum() > 0)
        assert bool((features.grad[1, 7:] == 0).all())
        assert bool(head.linear.weight.grad.abs().sum() > 0)


def test_padding_invariance():
    torch.manual_seed(0)
    head = HMMHead(4, 3, 2).double()
    features = torch.randn(2, 9, 4, dtype=torch.float64)
    features[1, 6:] = 1e6
    lengths = torch.tensor([9, 6])
    frames = torch.tensor([[0] * 3 + [2] * 4 + [1] * 2, [1] * 2 + [0] * 4 + [-1] * 3])
    transcripts = [[0, 2, 1], [1, 0]]
    for given in ({"frame_labels": frames}, {"transcripts": transcripts}):
        alone = 0.0
        for b, n in enumerate([9, 6]):
            one = {k: v[b : b + 1, :n] if k == "frame_labels" else v[b : b + 1] for k, v in given.items()}
            alone = alone + head.loss(features[b : b + 1, :n], **one) * n
        torch.testing.assert_close(head.loss(features, lengths, **given) * 15, alone)
    decoded = head.decode(features, lengths)
    assert decoded[1, 6:].tolist() == [-1] * 3
    assert torch.equal(decoded[1, :6], head.decode(features[1:, :6])[0])


def test_viterbi_recovers_an_easy_segmentation():
    torch.manual_seed(0)
    head = _identity_head(3, 3)
    frames = torch.tensor([[2] * 5 + [0] * 7 + [1] * 4 + [2] * 6, [1] * 8 + [0] * 6 + [-1] * 8])
    lengths = torch.tensor([22, 14])
    scores = _clear_features(frames, 3, 3) + torch.randn(2, 22, 9, dtype=torch.float64)
    assert torch.equal(head.decode(scores, lengths), frames)


def test_decoding_through_a_grammar_composite():
    """A network without label 2 (0 -> 1 -> 0 ... only) never outputs it, even where the scores say 2."""
    head = _identity_head(3, 2)
    frames = torch.tensor([[0] * 6 + [2] * 3 + [1] * 6])
    scores = _clear_features(frames, 3, 2, margin=2.0)
    scores[0, 6:9, 2:4] += 1.0  # label 1 second best on the label-2 frames
    grammar = head.compose(Network.from_edges([0, 1], [(0, 1), (1, 0)], [0]))
    assert head.decode(scores)[0].tolist() == frames[0].tolist()
    assert head.decode(scores, composite=grammar)[0].tolist() == [0] * 6 + [1] * 9
    with pytest.raises(ValueError, match="composite"):
        head.decode(scores, composite=HMMHead(6, 2, 3).free_loop)


def test_bad_input():
    head = HMMHead(4, 3, 3)
    features = torch.randn(2, 8, 4)
    lengths = torch.tensor([8, 6])
    frames = torch.tensor([[0] * 4 + [1] * 4, [2] * 6 + [-1] * 2])
    with pytest.raises(ValueError, match="exactly one"):
        head.loss(features, lengths)
    with pytest.raises(ValueError, match="exactly one"):
        head.loss(features, lengths, frames, [[0, 1], [2]])
    with pytest.raises(ValueError, match="frame_labels"):
        head.loss(features, lengths, frame_labels=frames[:, :5])
    with pytest.raises(ValueError, match="frame_labels"):
        head.loss(features, lengths, frame_labels=frames.masked_fill(frames == 2, 3))
    with pytest.raises(ValueError, match="frame_labels"):  # a run of 2 < 3 states before the last run
        head.loss(features, lengths, frame_labels=torch.tensor([[0] * 2 + [1] * 6, [2] * 8]))
    head.loss(features, lengths, frame_labels=torch.tensor([[0] * 6 + [1] * 2, [2] * 5 + [1] * 3]))
    with pytest.raises(ValueError, match="transcripts"):
        head.loss(features, lengths, transcripts=[[0, 1], [2, 0, 1]])  # 6 frames < 3 labels x 3 states
    with pytest.raises(ValueError, match="transcripts"):
        head.loss(features, lengths, transcripts=[[0, 1], []])
    with pytest.raises(ValueError, match="transcripts"):
        head.loss(features, lengths, transcripts=[[0, 3], [1]])
    with pytest.raises(ValueError, match="exit_prob"):
        HMMHead(4, 3, exit_prob=1.0)
    with pytest.raises(ValueError, match="states_per_label"):
        HMMHead(4, 3, states_per_label=0)


@pytest.mark.parametrize("supervision", ["frame_labels", "transcripts"])
def test_training_smoke_reaches_high_frame_accuracy(supervision):
    torch.manual_seed(0)
    generator = torch.Generator().manual_seed(0)
    encoder = BiGRUEncoder(2, hidden=16, layers=1, dropout=0.0)
    head = HMMHead(encoder.out_features, 3, states_per_label=3)
    optimizer = torch.optim.Adam([*encoder.parameters(), *head.parameters()], lr=2e-2)
    with one_thread():
        for _ in range(50):
            x, lengths, frames = toy_batch(16, generator)
            given = frames if supervision == "frame_labels" else [transcript_from_frames(y) for y in frames]
            loss = head.loss(encoder.sequence(x, lengths), lengths, **{supervision: given})
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        x, lengths, frames = toy_batch(64, generator)
        with torch.no_grad():
            accuracy = frame_accuracy(head.decode(encoder.sequence(x, lengths), lengths), frames)
    assert accuracy > 0.9, accuracy


def test_state_priors_follow_the_training_posteriors_and_divide_the_emissions():
    torch.manual_seed(0)
    head = HMMHead(4, 2, 2, state_priors=True)
    features, lengths = torch.randn(2, 6, 4), torch.tensor([6, 3])
    uniform = head.log_state_prior.clone()
    head.eval()
    scores = head.emission_scores(features, lengths)
    assert torch.equal(head.log_state_prior, uniform)  # evaluation leaves the prior alone
    torch.testing.assert_close(scores, head.log_emission(features) - uniform)
    head.train()
    head.emission_scores(features, lengths)
    valid_mean = torch.cat([head.log_emission(features)[0], head.log_emission(features)[1, :3]]).exp().mean(0)
    torch.testing.assert_close(head.log_state_prior.exp(), 0.9 * uniform.exp() + 0.1 * valid_mean)
    assert "log_state_prior" in head.state_dict()  # decoding after loading uses the trained prior


def test_viterbi_transcript_loss_is_the_frame_loss_on_the_explicit_duration_alignment():
    head = _identity_head(3, 2)
    head.transcript_loss = "viterbi"
    frames = torch.tensor([[0, 0, 0, 1, 1, 1, 1, 2, 2, 2], [2, 2, 2, 2, 0, 0, 0, -1, -1, -1]])
    features, lengths = _clear_features(frames, 3, 2), torch.tensor([10, 7])
    transcripts = [transcript_from_frames(y) for y in frames]
    head.eval()  # leaves the running label prior alone
    aligned = head.align(head.log_emission(features), lengths, transcripts)
    assert torch.equal(aligned, frames)  # clear scores: the alignment is the truth
    loss = head.loss(features, lengths, transcripts=transcripts)
    torch.testing.assert_close(loss, head.loss(features, lengths, frame_labels=frames))
    flat = head.align(head.log_emission(features), lengths, transcripts, flat_start=True)
    assert sorted(flat[0].bincount().tolist()) == [3, 3, 4]  # the flat start: a uniform segmentation
    with pytest.raises(ValueError, match="transcript_loss"):
        HMMHead(4, 3, transcript_loss="viterbi!")


def test_viterbi_training_smoke_loss_falls_and_segments_are_found():
    torch.manual_seed(0)
    generator = torch.Generator().manual_seed(0)
    encoder = BiGRUEncoder(2, hidden=16, layers=1, dropout=0.0)
    head = HMMHead(encoder.out_features, 3, states_per_label=3, transcript_loss="viterbi")
    optimizer = torch.optim.Adam([*encoder.parameters(), *head.parameters()], lr=2e-2)
    losses = []
    with one_thread():
        for step in range(40):
            x, lengths, frames = toy_batch(16, generator)
            transcripts = [transcript_from_frames(y) for y in frames]
            encoded = encoder.sequence(x, lengths)
            loss = head.loss(encoded, lengths, transcripts=transcripts, flat_start=step < 5)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(loss.item())
        x, lengths, frames = toy_batch(32, generator)
        head.eval()
        with torch.no_grad():
            accuracy = frame_accuracy(head.decode_segments(encoder.sequence(x, lengths), lengths), frames)
    assert all(torch.isfinite(torch.tensor(losses))) and sum(losses[-5:]) < sum(losses[:5])
    assert accuracy > 0.9, accuracy
