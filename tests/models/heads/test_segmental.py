"""Explicit-duration segmentation: both searches against brute force, the length model, the Segmenter."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch

from mmnet.models.heads.segmental import (
    LengthModel,
    Segmenter,
    align_transcript,
    decode_network,
    log_normal_lengths,
    runs,
)
from mmnet.models.hmm.topology import Network

NODES = [0, 1, 2, 0, 2]
EDGES = [(0, 1), (1, 2), (2, 3), (3, 4), (0, 0), (1, 0), (4, 1), (2, 4)]
STARTS = [0, 1]


def _score(scores: np.ndarray, labels: np.ndarray, log_lengths: np.ndarray) -> float:
    """A segmentation's score: frame scores of its segments' labels plus their length log probabilities."""
    total, start = 0.0, 0
    for label, size in runs(labels):
        total += scores[start : start + size, label].sum() + log_lengths[label, size]
        start += size
    return total


def _brute_force(scores, nodes, edges, starts, log_lengths, finals=None) -> float:
    """The best score over every segmentation of the frames and every path of the network."""
    steps, best = len(scores), -math.inf
    successors = {n: [b for a, b in edges if a == n and nodes[a] != nodes[b]] for n in range(len(nodes))}
    for k in range(1, steps + 1):
        for cuts in itertools.combinations(range(1, steps), k - 1):
            bounds = [0, *cuts, steps]
            sizes = [b - a for a, b in itertools.pairwise(bounds)]
            if max(sizes) >= log_lengths.shape[1]:
                continue
            paths = [[s] for s in starts]
            for _ in sizes[1:]:
                paths = [[*p, m] for p in paths for m in successors[p[-1]]]
            for path in paths:
                if finals is not None and path[-1] not in finals:
                    continue
                labels = np.concatenate([[nodes[n]] * d for n, d in zip(path, sizes, strict=True)])
                best = max(best, _score(scores, labels, log_lengths))
    return best


@pytest.mark.parametrize("seed", range(6))
def test_both_searches_find_the_best_segmentation_of_a_brute_force_enumeration(seed):
    rng = np.random.default_rng(seed)
    steps = int(rng.integers(3, 7))
    scores = rng.normal(size=(steps, 3))
    width = int(rng.integers(2, steps + 2))
    shortest = int(rng.integers(1, 3))
    log_lengths = log_normal_lengths(rng.normal(1, 0.5, 3), rng.uniform(0.3, 1, 3), width, shortest)
    best = _brute_force(scores, NODES, EDGES, STARTS, log_lengths)
    if math.isfinite(best):
        labels = decode_network(scores, NODES, EDGES, STARTS, log_lengths)
        assert _score(scores, labels, log_lengths) == pytest.approx(best)
    else:
        with pytest.raises(ValueError, match="no segmentation"):
            decode_network(scores, NODES, EDGES, STARTS, log_lengths)
    transcript = [2, 0, 1]
    best = _brute_force(scores, transcript, [(0, 1), (1, 2)], [0], log_lengths, finals=[2])
    if math.isfinite(best):
        labels = align_transcript(scores, transcript, log_lengths)
        assert [label for label, _ in runs(labels)] == transcript
        assert _score(scores, labels, log_lengths) == pytest.approx(best)
    else:
        with pytest.raises(ValueError, match="no segmentation"):
            align_transcript(scores, transcript, log_lengths)


def test_an_alignment_follows_clear_scores_and_the_length_model_decides_alone_on_flat_ones():
    truth = np.array([0] * 5 + [1] * 12 + [0] * 3)
    scores = np.where(np.arange(2) == truth[:, None], 2.0, -2.0)
    # centred on the mean segment length, as the flat start does (a log-normal's mode lies below its
    # median: with a broad one the best split of a fixed length would not be the uniform one)
    log_lengths = log_normal_lengths(np.log([20 / 3, 20 / 3]), np.array([0.5, 0.5]), 20)
    assert np.array_equal(align_transcript(scores, [0, 1, 0], log_lengths), truth)
    flat = align_transcript(np.zeros((20, 2)), [0, 1, 0], log_lengths)
    assert [size for _, size in runs(flat)] in ([7, 7, 6], [7, 6, 7], [6, 7, 7])  # uniform segmentation
    with pytest.raises(ValueError, match="duplicates"):
        align_transcript(scores, [0, 0, 1], log_lengths)


def test_log_normal_lengths_are_normalised_above_the_shortest_segment():
    log_p = log_normal_lengths(np.log([3.0, 30.0]), np.array([0.5, 0.7]), 200, min_frames=3)
    assert log_p.shape == (2, 201)
    assert np.isneginf(log_p[:, :3]).all()
    np.testing.assert_allclose(np.exp(log_p[:, 3:]).sum(axis=1), 1.0)
    assert int(np.argmax(log_p[1])) < 30  # the mode of a log-normal lies below its median


def test_the_length_model_starts_from_transcript_sizes_and_sequence_lengths_only():
    model = LengthModel(3, min_frames=2, std=0.5)
    with pytest.raises(RuntimeError, match="flat_start"):
        model.log_prob(10)
    model.flat_start([[0, 1], [2, 1, 0, 1]], [40, 40])
    np.testing.assert_allclose(model.mean_log.numpy(), (math.log(20) + math.log(10)) / 2)
    log_p = model.log_prob(1000)
    assert log_p.shape[0] == 3 and log_p.shape[1] - 1 == math.ceil(math.exp(model.mean_log[0] + 3 * 0.5))
    assert model.log_prob(30).shape == (3, 31)  # never longer than the sequence
    state = model.state_dict()
    assert {"mean_log", "std_log", "started"} <= set(state)


def test_the_segmenter_decodes_through_a_network_and_moves_its_prior_only_when_told():
    segmenter = Segmenter(3, min_frames=1)
    segmenter.lengths.flat_start([[0, 1, 2]], [30])
    lengths = torch.tensor([9, 6])
    log_post = torch.full((2, 9, 3), math.log(0.1))
    log_post[0, :, 2] = math.log(0.8)  # label 2 everywhere: the network below may not start with it
    prior = segmenter.log_prior.clone()
    scores = segmenter.scores(log_post)
    torch.testing.assert_close(scores, log_post - prior)
    network = Network.from_edges([0, 1, 2], [(0, 1), (1, 2)], [0])
    labels = segmenter.decode(scores, lengths, network)
    assert runs(labels[0].numpy())[0][0] == 0 and labels[1, 6:].tolist() == [-1] * 3
    assert segmenter.decode(scores, lengths)[0, :9].tolist() == [2] * 9  # the free loop allows it
    aligned = segmenter.align(scores, lengths, [[0, 2], [1, 0]])
    assert torch.equal(segmenter.log_prior, prior)
    assert [label for label, _ in runs(aligned[0].numpy())] == [0, 2] and aligned[1, 6:].tolist() == [-1] * 3
    segmenter.align(scores, lengths, [[0, 2], [1, 0]], update=True)  # training: the targets' frequencies
    frequency = torch.bincount(aligned[aligned >= 0], minlength=3) / 15
    expected = 0.9 * prior.exp() + 0.1 * frequency
    torch.testing.assert_close(segmenter.log_prior.exp(), expected / expected.sum())
