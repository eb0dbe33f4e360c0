"""Forward algorithm over left-to-right chains, in log space at every step (transcript supervision).

A transcript-supervised HMM sees each sequence through its own chain: the states of its transcript's label
models in order, each state either staying or moving one state on. Such a chain has two predecessors per
state, so its forward step is elementwise (``alpha_t(c) = logaddexp(alpha_{t-1}(c) + log stay(c),
alpha_{t-1}(c - 1) + log advance(c)) + log b_t(c)``), batched over sequences and states, and exact at any
dynamic range. The general :func:`mmnet.models.hmm.inference.forward` shifts each frame by its largest
alpha and works with ``exp`` of the rest, which drops states more than ~87 nats (float32) below that
largest one: harmless when the best path is always near the top, but a confident network early in
transcript training makes a dead-end alignment the top and loses the path that the transcript's end
forces (log-likelihood ``-inf``, no gradient). Autograd differentiates this recursion; there is no
hand-written adjoint.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["chain_forward"]

LOG_ZERO = -1e30
"""Finite stand-in for ``log 0`` inside the recursion: ``logaddexp(-inf, -inf)`` has a NaN gradient."""


def chain_forward(
    log_stay: Tensor, log_advance: Tensor, log_emission: Tensor, lengths: Tensor, chain_lengths: Tensor
) -> Tensor:
    """Log-likelihood of each sequence under its chain: start in state 0, end in its last state.

    Args:
        log_stay: ``[B, N]`` log probability of staying in chain state ``c`` for a frame.
        log_advance: ``[B, N]`` log probability of moving from state ``c - 1`` to ``c`` (column 0 unused).
        log_emission: ``[B, T, N]`` log emissions of the chain states (anything on padding frames and on
            states ``c >= chain_lengths[b]``; ``-inf`` allowed).
        lengths: long ``[B]`` frames per sequence, in ``[1, T]``.
        chain_lengths: long ``[B]`` states of each chain, in ``[1, N]``.

    Returns:
        ``[B]`` ``log p(O_1..O_lengths[b], q_last = chain_lengths[b] - 1)`` in nats; ``-inf`` where no path
        exists (a chain longer than its sequence, say).

    Raises:
        ValueError: on mismatched shapes or lengths out of range.
    """
    batch, frames, states = log_emission.shape
    if log_stay.shape != (batch, states) or log_advance.shape != (batch, states):
        raise ValueError(
            f"log_stay and log_advance must be [{batch}, {states}] like log_emission's [B, N], got "
            f"{list(log_stay.shape)} and {list(log_advance.shape)}"
        )
    for name, values, high in (("lengths", lengths, frames), ("chain_lengths", chain_lengths, states)):
        if values.shape != (batch,) or bool((values < 1).any()) or bool((values > high).any()):
            raise ValueError(f"{name} must be [{batch}] integers in [1, {high}], got {values.tolist()}")
    emission = log_emission.clamp(min=LOG_ZERO)
    stay, advance = log_stay.clamp(min=LOG_ZERO), log_advance[:, 1:].clamp(min=LOG_ZERO)
    blocked = torch.full((batch, 1), LOG_ZERO, dtype=emission.dtype, device=emission.device)
    alpha = torch.cat([emission[:, 0, :1], blocked.expand(batch, states - 1)], dim=1)
    last_state = (chain_lengths - 1).to(emission.device)[:, None]
    ends = [alpha.gather(1, last_state)[:, 0]]
    for t in range(1, int(lengths.max())):
        moved = torch.cat([blocked, alpha[:, :-1] + advance], dim=1)
        alpha = torch.logaddexp(alpha + stay, moved) + emission[:, t]
        ends.append(alpha.gather(1, last_state)[:, 0])
    log_likelihood = torch.stack(ends, dim=1).gather(1, (lengths - 1).to(emission.device)[:, None])[:, 0]
    return log_likelihood.masked_fill(log_likelihood < LOG_ZERO / 2, float("-inf"))
