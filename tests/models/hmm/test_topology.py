"""Topologies: the paper's left-to-right model, the free loop (Fig. 4), composite networks and grammars."""

from __future__ import annotations

import pytest
import torch

from mmnet.models.hmm import Network, compose, frames_to_labels, free_loop, left_to_right, viterbi


def test_left_to_right_is_equation_1():
    start, trans = left_to_right(3, dtype=torch.float64)
    assert start.tolist() == [1.0, 0.0, 0.0]
    assert trans.tolist() == [[0.5, 0.5, 0.0], [0.0, 0.5, 0.5], [0.0, 0.0, 1.0]]
    _, open_end = left_to_right(4, self_prob=0.7, absorbing_last=False, dtype=torch.float64)
    torch.testing.assert_close(open_end.sum(1), torch.tensor([1.0, 1.0, 1.0, 0.7], dtype=torch.float64))
    with pytest.raises(ValueError, match="self_prob"):
        left_to_right(3, self_prob=1.0)
    with pytest.raises(ValueError, match="n_states"):
        left_to_right(0)


def test_free_loop_structure():
    labels, per_label, exit_prob = 7, 3, 0.5
    loop = free_loop(labels, per_label, exit_prob=exit_prob)
    n = labels * per_label
    trans = loop.log_trans.exp()
    torch.testing.assert_close(trans.sum(1), torch.ones(n, dtype=torch.float64))
    first, last = torch.arange(0, n, per_label), torch.arange(per_label - 1, n, per_label)
    for i in last.tolist():
        expected = torch.zeros(n, dtype=torch.float64)
        expected[first] = exit_prob / labels
        expected[i] += 1 - exit_prob
        torch.testing.assert_close(trans[i], expected)  # every first state, and nothing else
    within = torch.block_diag(*[left_to_right(per_label, dtype=torch.float64)[1]] * labels)
    inner = torch.ones(n, dtype=torch.bool)
    inner[last] = False
    torch.testing.assert_close(trans[inner], within[inner])
    expected_start = torch.zeros(n, dtype=torch.float64)
    expected_start[first] = 1 / labels
    torch.testing.assert_close(loop.log_start.exp(), expected_start)
    assert loop.state_label.tolist() == [l for l in range(labels) for _ in range(per_label)]
    assert loop.state_node.tolist() == loop.state_label.tolist()
    assert loop.emission_index.tolist() == list(range(n))
    assert loop.log_end is None


def test_compose_gathers_per_label_emissions_for_repeated_instances():
    trans = [left_to_right(2, dtype=torch.float64)[1], left_to_right(3, dtype=torch.float64)[1]]
    net = Network.from_edges([1, 0, 1], [(0, 1), (1, 2)], start_nodes=[0], end_nodes=[2])
    composite = compose(trans, net, exit_prob=[0.2, 0.4])
    assert composite.state_label.tolist() == [1, 1, 1, 0, 0, 1, 1, 1]
    assert composite.state_node.tolist() == [0, 0, 0, 1, 1, 2, 2, 2]
    assert composite.emission_index.tolist() == [2, 3, 4, 0, 1, 2, 3, 4]
    probs = composite.log_trans.exp()
    assert probs[2, 3].item() == pytest.approx(0.4) and probs[2, 2].item() == pytest.approx(0.6)
    assert probs[4, 5].item() == pytest.approx(0.2) and probs[4, 4].item() == pytest.approx(0.8)
    assert probs[7, 7].item() == 1.0  # no successor: the model's absorbing last state
    assert composite.log_start.exp().tolist() == [1.0] + [0.0] * 7
    assert torch.isneginf(composite.log_end[:7]).all() and composite.log_end[7] == 0

    per_label = [torch.randn(2, 5, 2, dtype=torch.float64), torch.randn(2, 5, 3, dtype=torch.float64)]
    lengths = torch.tensor([5, 3])
    emission = composite.log_emission(per_label, lengths)
    last = torch.zeros(2, 5, dtype=torch.bool)
    last[0, 4] = last[1, 2] = True  # each sequence's final frame gets log_end
    torch.testing.assert_close(emission[..., 3:5][~last], per_label[0][~last])
    torch.testing.assert_close(emission[..., 5:8][~last], per_label[1][~last])
    gathered = torch.cat(per_label, -1)[..., composite.emission_index]
    torch.testing.assert_close(emission[last], gathered[last] + composite.log_end)


def test_grammar_as_a_product_network_forbids_other_orders():
    """The topology module's recipe: "open, then pour, then close", with garbage (label 3) anywhere."""
    open_, pour, close, garbage = range(4)
    arcs = [(0, open_, 1), (1, pour, 2), (2, close, 3)] + [(q, garbage, q) for q in range(4)]
    q0, finals = 0, {3}
    labels = [l for _, l, _ in arcs]
    edges = [(i, k) for i, (_, _, to) in enumerate(arcs) for k, (fr, _, _) in enumerate(arcs) if fr == to]
    start = [i for i, (fr, _, _) in enumerate(arcs) if fr == q0]
    end = [i for i, (_, _, to) in enumerate(arcs) if to in finals]
    trans = [left_to_right(2, dtype=torch.float64)[1]] * 4
    composite = compose(trans, Network.from_edges(labels, edges, start, end))

    means = torch.tensor([0.0, 5.0, 10.0, -5.0], dtype=torch.float64)
    # the data look like close, pour, open: the grammar must still decode open first and close last
    x = torch.cat([torch.full((6,), 10.0), torch.full((6,), 5.0), torch.full((6,), 0.0)]).double()
    per_label = [-0.5 * (x[None, :, None] - m) ** 2 * torch.ones(1, 1, 2, dtype=torch.float64) for m in means]
    paths, scores = viterbi(composite.log_start, composite.log_trans, composite.log_emission(per_label))
    decoded = frames_to_labels(paths, composite.state_label)[0].tolist()
    assert torch.isfinite(scores).all()
    order = [l for i, l in enumerate(decoded) if l != garbage and (i == 0 or decoded[i - 1] != l)]
    assert order == [open_, pour, close]


def test_free_loop_viterbi_segments_a_continuous_sequence():
    torch.manual_seed(0)
    loop = free_loop(3, 3)
    means = torch.tensor([-6.0, 0.0, 6.0], dtype=torch.float64)
    truth = [2] * 12 + [0] * 9 + [1] * 15 + [2] * 8
    x = means[truth] + 0.5 * torch.randn(len(truth), dtype=torch.float64)
    per_label = [-0.5 * (x[None, :, None] - m) ** 2 * torch.ones(1, 1, 3, dtype=torch.float64) for m in means]
    pad = torch.zeros(1, 4, 9, dtype=torch.float64)
    emission = torch.cat([loop.log_emission(per_label), pad], 1)
    paths, _ = viterbi(loop.log_start, loop.log_trans, emission, torch.tensor([len(truth)]))
    labels = frames_to_labels(paths, loop.state_label)
    assert labels[0, : len(truth)].tolist() == truth
    assert (labels[0, len(truth) :] == -1).all()


def test_composite_to_changes_dtype_and_device():
    loop = free_loop(2, 2).to(torch.float32)
    assert loop.log_trans.dtype == torch.float32 and loop.state_label.dtype == torch.long


def test_bad_networks_raise_value_error():
    trans = [left_to_right(2)[1]]
    with pytest.raises(ValueError, match="node indices"):
        Network.from_edges([0, 0], [(0, 2)], start_nodes=[0])
    with pytest.raises(ValueError, match="start must be"):
        Network.from_edges([0, 0], [(0, 1)], start_nodes=[])
    with pytest.raises(ValueError, match="only 1 models"):
        compose(trans, Network.from_edges([0, 1], [(0, 1)], start_nodes=[0]))
    with pytest.raises(ValueError, match="exit_prob"):
        compose(trans, Network.from_edges([0], [(0, 0)], start_nodes=[0]), exit_prob=0.0)
    with pytest.raises(ValueError, match="edge_weights"):
        Network.from_edges([0, 0], [(0, 1)], start_nodes=[0], edge_weights=[1.0, 2.0])
