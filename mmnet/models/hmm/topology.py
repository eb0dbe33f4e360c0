"""HMM topologies: the paper's left-to-right label model and composite networks for continuous recognition.

A composite HMM is built HTK "word network" style from per-label models: a :class:`Network` has nodes,
each an instance of one label's model, allowed edges between nodes, start nodes and (optionally) end
nodes. :func:`compose` lays the instances' states side by side (node-major), keeps each model's own
transitions inside its node, and gives the last state of every node an exit probability spread over the
node's successors, entering each successor through its model's start distribution. :func:`free_loop` is
the paper's Fig. 4: one node per label, every last state connected to every first state.

Grammars. A finite-state automaton over labels (states ``Q``, start ``q0``, finals ``F``, arcs
``q --l--> q'``) constrains the order of labels, e.g. "open milk, then pour milk, then close milk, with
garbage anywhere". Expand it as a product network with one node per arc ``(q, l, q')``, labelled ``l``:
an edge from node ``(q, l, q')`` to every node ``(q', l', q'')`` leaving ``q'``, start nodes the arcs
leaving ``q0``, end nodes the arcs entering ``F``. With arcs ``a = (q, l, q')`` listed in ``arcs``::

    labels = [l for _, l, _ in arcs]
    edges = [(i, k) for i, (_, _, to) in enumerate(arcs) for k, (fr, _, _) in enumerate(arcs) if fr == to]
    start = [i for i, (fr, _, _) in enumerate(arcs) if fr == q0]
    end = [i for i, (_, _, to) in enumerate(arcs) if to in finals]
    net = Network.from_edges(labels, edges, start, end)
    composite = compose(trans_per_label, net, exit_prob=0.5)

Self-loops on the automaton (repeats of an action) are arcs ``(q, l, q)`` like any other; the emission of
a node is that of its label's model whatever the automaton state, so instances share parameters.

Conventions: model inputs are in probability space; the composite is returned in log space, ready for
:mod:`mmnet.models.hmm.inference`. Decode with :func:`~mmnet.models.hmm.viterbi` on
``composite.log_emission(per_label)``, then :func:`frames_to_labels`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = ["Composite", "Network", "compose", "frames_to_labels", "free_loop", "left_to_right"]


def left_to_right(
    n_states: int = 3, self_prob: float = 0.5, absorbing_last: bool = True, *, dtype=None, device=None
) -> tuple[Tensor, Tensor]:
    """The paper's left-to-right label model (Eq. 1): start in state 0, stay or move one state right.

    Args:
        n_states: ``S``.
        self_prob: ``A(i, i)``; ``A(i, i + 1) = 1 - self_prob`` (the paper: 0.5).
        absorbing_last: ``A(S-1, S-1) = 1`` (the paper); otherwise ``self_prob``, and the last row sums to
            ``self_prob``: the missing mass is the model's exit.
        dtype, device: of the results.

    Returns:
        ``start [S]`` = (1, 0, ..., 0) and ``trans [S, S]``, probabilities.

    Raises:
        ValueError: if ``n_states < 1`` or ``self_prob`` is outside ``(0, 1)``.
    """
    if isinstance(n_states, bool) or not isinstance(n_states, int) or n_states < 1:
        raise ValueError(f"n_states must be a positive integer, got {n_states!r}")
    if not 0 < self_prob < 1:
        raise ValueError(f"self_prob must lie in (0, 1), got {self_prob!r}")
    kw = {"dtype": dtype if dtype is not None else torch.get_default_dtype(), "device": device}
    start = torch.zeros(n_states, **kw)
    start[0] = 1.0
    index = torch.arange(n_states - 1, device=device)
    trans = torch.diag(torch.full((n_states,), self_prob, **kw))
    trans[index, index + 1] = 1.0 - self_prob
    if absorbing_last:
        trans[-1, -1] = 1.0
    return start, trans


@dataclass(frozen=True)
class Network:
    """Nodes (model instances of labels) and the allowed successions between them.

    Attributes:
        node_labels: ``[K]`` long, the label (index into the per-label models) of each node.
        successors: ``[K, K]`` weights >= 0, row = from node: where an instance may continue (0: not
            allowed); each nonzero row is normalised by :func:`compose`.
        start: ``[K]`` weights >= 0 of the nodes a sequence may begin in (normalised by :func:`compose`).
        end: ``[K]`` bool, the nodes a sequence may end in (in their last state), or None for any state.
    """

    node_labels: Tensor
    successors: Tensor
    start: Tensor
    end: Tensor | None = None

    def __post_init__(self) -> None:
        k = self.node_labels.shape[0] if self.node_labels.dim() == 1 else -1
        if k < 1 or self.node_labels.is_floating_point() or int(self.node_labels.min()) < 0:
            raise ValueError(
                f"node_labels must be [K] non-negative integers, K >= 1, got {self.node_labels!r}"
            )
        if self.successors.shape != (k, k) or not bool((self.successors >= 0).all()):
            raise ValueError(
                f"successors must be [K, K] = [{k}, {k}] weights >= 0, got {tuple(self.successors.shape)}"
            )
        if self.start.shape != (k,) or not bool((self.start >= 0).all()) or not float(self.start.sum()) > 0:
            raise ValueError(
                f"start must be [K] = [{k}] weights >= 0 with a positive sum, got {self.start!r}"
            )
        if self.end is not None and (
            self.end.shape != (k,) or self.end.dtype != torch.bool or not bool(self.end.any())
        ):
            raise ValueError(f"end must be None or bool [K] = [{k}] with at least one True, got {self.end!r}")

    @property
    def n_nodes(self) -> int:
        return self.node_labels.shape[0]

    @classmethod
    def from_edges(
        cls,
        node_labels: Sequence[int],
        edges: Iterable[tuple[int, int]],
        start_nodes: Sequence[int],
        end_nodes: Sequence[int] | None = None,
        edge_weights: Sequence[float] | None = None,
    ) -> Network:
        """A network from lists: ``edges`` are ``(from_node, to_node)`` pairs (uniform unless weighted).

        Args:
            node_labels: label of each node.
            edges: allowed successions.
            start_nodes: nodes a sequence may begin in (uniformly).
            end_nodes: nodes a sequence may end in, or None for any.
            edge_weights: one weight > 0 per edge (relative within a from-node), or None for uniform.

        Raises:
            ValueError: on node indices out of range or weights that do not match the edges.
        """
        k = len(node_labels)
        edges = list(edges)
        weights = [1.0] * len(edges) if edge_weights is None else list(edge_weights)
        if len(weights) != len(edges) or any(not w > 0 for w in weights):
            raise ValueError(f"edge_weights must be {len(edges)} positive numbers, got {edge_weights!r}")
        nodes = [n for edge in edges for n in edge] + list(start_nodes) + list(end_nodes or [])
        if any(not 0 <= n < k for n in nodes):
            raise ValueError(f"node indices must lie in [0, {k}), got {sorted(set(nodes))}")
        successors = torch.zeros(k, k, dtype=torch.float64)
        for (a, b), w in zip(edges, weights, strict=True):
            successors[a, b] = w
        start = torch.zeros(k, dtype=torch.float64)
        start[list(start_nodes)] = 1.0
        end = None
        if end_nodes is not None:
            end = torch.zeros(k, dtype=torch.bool)
            end[list(end_nodes)] = True
        return cls(torch.as_tensor(list(node_labels), dtype=torch.long), successors, start, end)


@dataclass(frozen=True)
class Composite:
    """A composite HMM over ``N`` states (node-major), in log space.

    Attributes:
        log_start: ``[N]``.
        log_trans: ``[N, N]``, row = from state.
        log_end: ``[N]``, 0 at the last state of every end node and ``-inf`` elsewhere, or None (any
            final state); applied by :meth:`log_emission` when given ``lengths``.
        state_label: ``[N]`` long, the label of each state.
        state_node: ``[N]`` long, the network node of each state.
        emission_index: ``[N]`` long, the column of each state in the per-label emissions concatenated in
            label order (label 0's states first): composite emission = that of the node's label model.
    """

    log_start: Tensor
    log_trans: Tensor
    log_end: Tensor | None
    state_label: Tensor
    state_node: Tensor
    emission_index: Tensor

    @property
    def n_states(self) -> int:
        return self.log_start.shape[0]

    def to(self, dtype: torch.dtype | None = None, device: torch.device | str | None = None) -> Composite:
        """A copy with the log-probabilities in ``dtype`` and every tensor on ``device``."""

        def move(t: Tensor | None, floating: bool) -> Tensor | None:
            return None if t is None else t.to(device=device, dtype=dtype if floating else None)

        return Composite(
            log_start=move(self.log_start, True),
            log_trans=move(self.log_trans, True),
            log_end=move(self.log_end, True),
            state_label=move(self.state_label, False),
            state_node=move(self.state_node, False),
            emission_index=move(self.emission_index, False),
        )

    def log_emission(self, per_label: Sequence[Tensor], lengths: Tensor | None = None) -> Tensor:
        """Composite emissions ``[B, T, N]`` from per-label ones (``per_label[l]: [B, T, S_l]``).

        With end nodes, ``log_end`` is added at each sequence's last frame (``lengths``, or ``T``), so that
        :mod:`~mmnet.models.hmm.inference` only counts paths that end in an end node's last state.
        """
        out = torch.cat(list(per_label), dim=-1)[..., self.emission_index.to(per_label[0].device)]
        if self.log_end is None:
            return out
        batch, frames = out.shape[:2]
        last = lengths.long() - 1 if lengths is not None else torch.full((batch,), frames - 1)
        out = out.clone()
        out[torch.arange(batch, device=out.device), last.to(out.device)] += self.log_end.to(out)
        return out


def _probabilities(name: str, values: Tensor, shape: tuple[int, ...]) -> Tensor:
    values = torch.as_tensor(values, dtype=torch.float64)
    if values.shape != shape or not bool((values >= 0).all()) or not bool(torch.isfinite(values).all()):
        raise ValueError(f"{name} must be finite probabilities of shape {shape}, got {tuple(values.shape)}")
    return values


def compose(
    trans: Sequence[Tensor],
    network: Network,
    exit_prob: float | Sequence[float] | Tensor = 0.5,
    starts: Sequence[Tensor] | None = None,
) -> Composite:
    """A composite HMM from per-label models and a network of their instances.

    Inside a node the label model's transitions apply, except its last state's row, which is rescaled to
    sum to ``1 - exit_prob[label]`` (for an absorbing last state: self-loop ``1 - exit_prob``); the exit
    mass goes to the node's successors in proportion to the network's weights, into each successor's
    states by its model's start distribution. A node without successors keeps its last row unchanged.

    Args:
        trans: per-label transition matrices ``[S_l, S_l]`` (probabilities, row = from state); the last
            state is the exit state.
        network: nodes, edges, start and end nodes; its labels index ``trans``.
        exit_prob: per label (``[L]``) or one for all, in ``(0, 1]``.
        starts: per-label entry distributions ``[S_l]``, or None for the first state.

    Returns:
        The :class:`Composite`, with ``log_trans`` rows summing to 1 (in probability) wherever the models'
        rows do and the node has successors or an absorbing model.

    Raises:
        ValueError: on shapes that do not match, probabilities out of range, labels without a model, or a
            model whose last row is all zero.
    """
    n_labels = len(trans)
    labels = network.node_labels.tolist()
    if max(labels) >= n_labels:
        raise ValueError(f"network uses label {max(labels)} but only {n_labels} models were given")
    mats = []
    for l, a in enumerate(trans):
        size = a.shape[0] if a.dim() == 2 else 0
        mats.append(_probabilities(f"trans[{l}]", a, (size, size)))
        if size < 1 or not float(mats[-1][-1].sum()) > 0:
            raise ValueError(f"trans[{l}] must be a non-empty square matrix with a nonzero last row")
    if starts is None:
        entries = [torch.nn.functional.one_hot(torch.tensor(0), m.shape[0]).double() for m in mats]
    else:
        if len(starts) != n_labels:
            raise ValueError(f"starts must have one entry per label ({n_labels}), got {len(starts)}")
        entries = [
            _probabilities(f"starts[{l}]", s, (m.shape[0],))
            for l, (s, m) in enumerate(zip(starts, mats, strict=True))
        ]
        entries = [e / e.sum() for e in entries]
    exits = torch.as_tensor(exit_prob, dtype=torch.float64).expand(n_labels)
    if not bool(((exits > 0) & (exits <= 1)).all()):
        raise ValueError(f"exit_prob must lie in (0, 1], got {exit_prob!r}")

    sizes = [mats[l].shape[0] for l in labels]
    offsets = [0]
    for size in sizes:
        offsets.append(offsets[-1] + size)
    n = offsets[-1]
    label_offsets = torch.tensor([0] + [m.shape[0] for m in mats]).cumsum(0)
    trans_out = torch.zeros(n, n, dtype=torch.float64)
    start_out = torch.zeros(n, dtype=torch.float64)
    end_out = None if network.end is None else torch.full((n,), float("-inf"), dtype=torch.float64)
    successors = network.successors.double()
    start_nodes = network.start.double() / network.start.double().sum()
    for k, l in enumerate(labels):
        lo, hi = offsets[k], offsets[k + 1]
        trans_out[lo:hi, lo:hi] = mats[l]
        start_out[lo:hi] = start_nodes[k] * entries[l]
        if end_out is not None and bool(network.end[k]):
            end_out[hi - 1] = 0.0
        row = successors[k]
        if float(row.sum()) > 0:
            trans_out[hi - 1, lo:hi] *= (1 - exits[l]) / mats[l][-1].sum()
            for j in torch.nonzero(row).flatten().tolist():
                trans_out[hi - 1, offsets[j] : offsets[j + 1]] += (
                    exits[l] * row[j] / row.sum() * entries[labels[j]]
                )

    state_node = torch.repeat_interleave(torch.arange(len(labels)), torch.tensor(sizes))
    state_label = network.node_labels[state_node]
    within = torch.arange(n) - torch.tensor(offsets[:-1])[state_node]
    return Composite(
        log_start=start_out.log(),
        log_trans=trans_out.log(),
        log_end=end_out,
        state_label=state_label,
        state_node=state_node,
        emission_index=label_offsets[state_label] + within,
    )


def free_loop(
    n_labels: int,
    states_per_label: int = 3,
    self_prob: float = 0.5,
    exit_prob: float | Sequence[float] | Tensor = 0.5,
    trans: Sequence[Tensor] | None = None,
) -> Composite:
    """The paper's free loop (Fig. 4): one node per label, each last state connected to every first state.

    Sequences may start in any label (uniformly) and end anywhere.

    Args:
        n_labels: ``L``.
        states_per_label: states of each :func:`left_to_right` model (used when ``trans`` is None).
        self_prob: their self-transition probability.
        exit_prob: exit probability of each last state, spread uniformly over the ``L`` first states.
        trans: trained per-label transition matrices instead of fresh left-to-right ones.

    Returns:
        The :class:`Composite` over ``sum_l S_l`` states, label ``l``'s states at ``[offset_l, offset_l +
        S_l)``.
    """
    if isinstance(n_labels, bool) or not isinstance(n_labels, int) or n_labels < 1:
        raise ValueError(f"n_labels must be a positive integer, got {n_labels!r}")
    if trans is None:
        trans = [left_to_right(states_per_label, self_prob, dtype=torch.float64)[1]] * n_labels
    network = Network(
        torch.arange(n_labels), torch.ones(n_labels, n_labels, dtype=torch.float64), torch.ones(n_labels)
    )
    return compose(trans, network, exit_prob)


def frames_to_labels(paths: Tensor, state_label: Tensor) -> Tensor:
    """Per-frame label ids ``[B, T]`` (-1 on padding) from Viterbi ``paths [B, T]`` of composite states."""
    labels = state_label.to(paths.device)[paths.clamp_min(0)]
    return labels.masked_fill(paths < 0, -1)
