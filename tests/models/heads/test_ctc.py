"""CTC head: transcripts, the loss against torch's and a hand computation, decoding, forced alignment, and a
training smoke on a toy segmentation problem. ``toy_batch`` is shared with the HMM head's tests."""

from __future__ import annotations

import contextlib
import itertools

import pytest
import torch
from torch import nn

from mmnet.models.heads import CTCHead, check_transcripts, transcript_from_frames
from mmnet.models.heads.ctc import _ctc_nll
from mmnet.models.sequence import TemporalConvEncoder, frame_mask

TOY_MEANS = 1.5 * torch.tensor([[1.0, 0.0], [-0.5, 0.87], [-0.5, -0.87]])


def toy_batch(batch: int, generator: torch.Generator, noise: float = 0.6):
    """Piecewise-constant noisy 2-D sequences over 3 labels: 2-4 segments of 6-14 frames in random order
    (no label twice in a row), each frame the label's mean plus Gaussian noise.

    Returns:
        x ``[B, T, 2]`` (zeros on padding), lengths ``[B]``, frame labels ``[B, T]`` (``-1`` on padding).
    """
    sequences = []
    for _ in range(batch):
        labels = [int(torch.randint(3, (), generator=generator))]
        for _ in range(int(torch.randint(1, 4, (), generator=generator))):
            labels.append((labels[-1] + int(torch.randint(1, 3, (), generator=generator))) % 3)
        runs = torch.randint(6, 15, (len(labels),), generator=generator)
        sequences.append(torch.tensor(labels).repeat_interleave(runs))
    lengths = torch.tensor([len(y) for y in sequences])
    frames = torch.full((batch, int(lengths.max())), -1)
    for b, y in enumerate(sequences):
        frames[b, : len(y)] = y
    x = TOY_MEANS[frames.clamp(min=0)] + noise * torch.randn(*frames.shape, 2, generator=generator)
    return x * frame_mask(lengths, frames.shape[1])[..., None], lengths, frames


@contextlib.contextmanager
def one_thread():
    """Run torch on one thread: on a shared CPU, two threads spend small steps waiting on each other."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def frame_accuracy(predicted: torch.Tensor, frames: torch.Tensor) -> float:
    """Fraction of valid frames (``frames >= 0``) whose predicted label is right."""
    valid = frames >= 0
    return float((predicted[valid] == frames[valid]).float().mean())


def _identity_head(n_labels: int) -> CTCHead:
    """A head whose inputs are its logits (so hand-built log posteriors pass through unchanged)."""
    head = CTCHead(n_labels + 1, n_labels).double()
    with torch.no_grad():
        head.linear.weight.copy_(torch.eye(n_labels + 1))
        head.linear.bias.zero_()
    return head


def test_transcript_from_frames():
    frames = torch.tensor([6, 6, 0, 0, 6, 1, 1, 6, 1, -1, -1])
    assert transcript_from_frames(frames) == [6, 0, 6, 1, 6, 1]
    assert transcript_from_frames(frames, background=6) == [0, 1]
    assert transcript_from_frames([2, 2, 2]) == [2]
    assert transcript_from_frames(torch.full((4,), -1)) == []
    with pytest.raises(ValueError, match="frame_labels"):
        transcript_from_frames(torch.zeros(2, 3, dtype=torch.long))


def test_check_transcripts():
    assert check_transcripts([[1, 1, 0], torch.tensor([2]), []], 3, 3) == [[1, 0], [2], []]
    with pytest.raises(ValueError, match="transcripts"):
        check_transcripts([[1, 3]], 1, 3)
    with pytest.raises(ValueError, match="transcripts"):
        check_transcripts([[1]], 2, 3)
    with pytest.raises(ValueError, match="transcripts"):
        check_transcripts([torch.tensor([0.0])], 1, 3)


def test_loss_equals_torch_ctc_loss_on_collapsed_targets():
    torch.manual_seed(0)
    head = _identity_head(3)
    logits = torch.randn(3, 8, 4, dtype=torch.float64)
    lengths = torch.tensor([8, 6, 5])
    targets = [[0, 1, 2], [1, 1, 0], [2]]
    reference = nn.CTCLoss(blank=3, reduction="sum")(
        logits.log_softmax(-1).transpose(0, 1),
        torch.tensor([0, 1, 2, 1, 0, 2]),
        lengths,
        torch.tensor([3, 2, 1]),
    )
    torch.testing.assert_close(head.loss(logits, lengths, targets), reference / 19, rtol=0, atol=1e-12)


def test_loss_by_hand_on_two_frames():
    head = _identity_head(1)
    logits = torch.tensor([[[0.3, -0.2], [1.1, 0.4]]], dtype=torch.float64)
    p = logits[0].softmax(-1)  # [t, (label, blank)]
    likelihood = p[0, 0] * p[1, 0] + p[0, 0] * p[1, 1] + p[0, 1] * p[1, 0]  # a a, a _, _ a
    torch.testing.assert_close(head.loss(logits, None, [[0]]), -likelihood.log() / 2)


def test_loss_is_differentiable_and_rejects_impossible_targets():
    head = CTCHead(5, 3)
    features = torch.randn(2, 4, 5, requires_grad=True)
    head.loss(features, torch.tensor([4, 2]), [[0, 1], [2]]).backward()
    assert features.grad is not None
    assert head.linear.weight.grad is not None
    with pytest.raises(ValueError, match="targets"):
        head.loss(features, torch.tensor([4, 2]), [[0, 1], [2, 0, 1]])
    with pytest.raises(ValueError, match="transcripts"):
        head.loss(features, torch.tensor([4, 2]), [[0, 3], [2]])


def _peaky(tokens_at: dict[int, int], sides: list[int], n_labels: int = 3) -> torch.Tensor:
    """Log posteriors ``[T, C]``: a spike of ``tokens_at[t]`` at frame ``t``, blank elsewhere, and among the
    non-blank classes ``sides[t]`` slightly ahead (the side a blank frame resembles)."""
    logits = torch.full((len(sides), n_labels + 1), -4.0, dtype=torch.float64)
    logits[:, n_labels] = 3.0
    logits[torch.arange(len(sides)), sides] = -2.0
    for t, token in tokens_at.items():
        logits[t, token] = 5.0
    return logits.log_softmax(-1)


def test_best_path_decoding():
    head = _identity_head(3)
    # frames: a a _ b b _ _ b a | padding
    path = torch.tensor([0, 0, 3, 1, 1, 3, 3, 1, 0, 2, 2])
    posterior = torch.nn.functional.one_hot(path, 4).double() * 4.0
    features = torch.stack([posterior, posterior.flip(0)])
    assert head.decode(features, torch.tensor([9, 4])) == [[0, 1, 1, 0], [2, 0, 1]]
    assert head.decode(features[:1]) == [[0, 1, 1, 0, 2]]


def test_forced_alignment_segments_a_clear_example():
    head = _identity_head(3)
    sides = [2] * 6 + [0] * 5 + [1] * 4  # true segmentation: 2 x6, 0 x5, 1 x4
    features = _peaky({2: 2, 8: 0, 12: 1}, sides)[None]
    assert head.decode(features) == [[2, 0, 1]]
    expected = torch.tensor([sides])
    assert torch.equal(head.segment(features), expected)
    assert torch.equal(head.segment(features, transcripts=[[2, 2, 0, 1]]), expected)
    # a given transcript overrides the posteriors' own: the 0 run goes to its neighbours (which is a tie)
    forced = head.segment(features, transcripts=[[2, 1]])[0]
    assert transcript_from_frames(forced) == [2, 1]
    assert forced[:6].tolist() == [2] * 6 and forced[11:].tolist() == [1] * 4


def test_segment_pads_and_falls_back_on_empty_transcripts():
    head = _identity_head(3)
    sides = [1] * 7
    clear = _peaky({3: 1}, sides)
    blank_only = _peaky({}, [0, 0, 0, 0, 2, 2, 2])
    features = torch.stack([clear, blank_only])
    assert head.decode(features, torch.tensor([7, 4])) == [[1], []]
    labels = head.segment(features, torch.tensor([7, 4]))
    assert labels.tolist() == [[1] * 7, [0] * 4 + [-1] * 3]
    with pytest.raises(ValueError, match="transcripts"):
        head.segment(features, torch.tensor([7, 2]), transcripts=[[1], [0, 1, 2]])


def test_training_smoke_reaches_high_frame_accuracy():
    """Best-path transcripts, then forced alignment. CTC places its spikes anywhere in a segment, so frame
    boundaries are off by a frame or two: a small receptive field (7 frames) keeps them near the content."""
    torch.manual_seed(0)
    generator = torch.Generator().manual_seed(0)
    encoder = TemporalConvEncoder(2, channels=32, layers=2, kernel=3, dropout=0.0)
    head = CTCHead(encoder.out_features, 3)
    optimizer = torch.optim.Adam([*encoder.parameters(), *head.parameters()], lr=1e-2)
    with one_thread():
        for _ in range(150):
            x, lengths, frames = toy_batch(16, generator, noise=0.3)
            transcripts = [transcript_from_frames(y) for y in frames]
            loss = head.loss(encoder.sequence(x, lengths), lengths, transcripts)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        x, lengths, frames = toy_batch(64, generator, noise=0.3)
        with torch.no_grad():
            accuracy = frame_accuracy(head.segment(encoder.sequence(x, lengths), lengths), frames)
    assert accuracy > 0.9, accuracy


def test_segmental_loss_is_per_segment_ctc_plus_the_label_factor_on_the_flat_start():
    torch.manual_seed(0)
    head = CTCHead(4, 3, alignment="segmental").double()
    features, lengths = torch.randn(2, 9, 4, dtype=torch.float64), torch.tensor([9, 6])
    transcripts = [[0, 2, 1], [1, 0]]
    loss = head.loss(features, lengths, transcripts, flat_start=True)
    log_probs = head.log_probs(features)
    label_log_post = head.label_log_posteriors(log_probs)
    expected = 0.0
    for b, sizes in ((0, [3, 3, 3]), (1, [3, 3])):  # the uniform segmentation of each transcript
        start = 0
        for label, size in zip(transcripts[b], sizes, strict=True):
            piece = log_probs[b, start : start + size, None]
            target, sizes_ = torch.tensor([[label]]), (torch.tensor([size]), torch.tensor([1]))
            expected += nn.functional.ctc_loss(piece, target, *sizes_, blank=3, reduction="sum")
            expected -= label_log_post[b, start : start + size, label].sum()
            start += size
    torch.testing.assert_close(loss, expected / 15)
    loss.backward()
    assert all(torch.isfinite(p.grad).all() for p in head.parameters())


def test_segmental_training_smoke_loss_falls_and_segments_are_found():
    """Transcripts only: Viterbi alignment with the length model, CTC within segments and the label factor;
    decoded by explicit-duration Viterbi through the free loop."""
    torch.manual_seed(0)
    generator = torch.Generator().manual_seed(0)
    encoder = TemporalConvEncoder(2, channels=16, layers=2, kernel=3, dropout=0.0)
    head = CTCHead(encoder.out_features, 3, alignment="segmental")
    optimizer = torch.optim.Adam([*encoder.parameters(), *head.parameters()], lr=1e-2)
    losses = []
    with one_thread():
        for step in range(60):
            x, lengths, frames = toy_batch(8, generator)
            transcripts = [transcript_from_frames(y) for y in frames]
            loss = head.loss(encoder.sequence(x, lengths), lengths, transcripts, flat_start=step < 5)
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


def test_ctc_of_scores_that_are_not_a_log_softmax_has_the_finite_difference_gradient():
    """torch's CTC kernels return the gradient of a folded-in log-softmax; ``_ctc_nll`` corrects it."""
    torch.manual_seed(0)
    shift = 0.3 * torch.randn(4, dtype=torch.float64)  # scaled likelihoods, say: rows no longer sum to 1
    scores = (torch.randn(6, 2, 4, dtype=torch.float64).log_softmax(-1) + shift).requires_grad_()
    targets, lengths = [[1, 2], [3]], torch.tensor([6, 4])
    loss = _ctc_nll(scores, targets, lengths, blank=0)
    (grad,) = torch.autograd.grad(loss, scores)
    numeric, step = torch.zeros_like(grad), 1e-6
    for index in itertools.product(*map(range, scores.shape)):
        bump = torch.zeros_like(scores)
        bump[index] = step
        up = _ctc_nll(scores.detach() + bump, targets, lengths, blank=0)
        down = _ctc_nll(scores.detach() - bump, targets, lengths, blank=0)
        numeric[index] = (up - down) / (2 * step)
    torch.testing.assert_close(grad, numeric, atol=1e-6, rtol=1e-5)
    assert grad[4:, 1].abs().max() == 0  # padding frames get none
