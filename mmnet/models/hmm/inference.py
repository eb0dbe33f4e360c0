"""HMM inference in log space, batched over padded sequences: forward, backward, posteriors and Viterbi.

Every function takes the same model and data:

- ``log_start [S]``: log initial state probabilities, log pi(s);
- ``log_trans [S, S]``: log transition probabilities, row = from state: ``log_trans[i, j] = log A(i, j)``;
- ``log_emission [B, T, S]``: log observation densities, ``log b_t(s)`` for frame ``t`` of sequence ``b``
  (natural log, e.g. from :meth:`mmnet.models.hmm.DiagonalGaussian.log_prob`);
- ``lengths [B]`` (integer tensor, ``1 <= lengths <= T``) or None for all ``T``: frames ``t >= lengths[b]``
  are padding, never read (they may hold anything, NaN included) and filled with a documented value in
  every ``[B, T, ...]`` result.

``-inf`` entries are allowed anywhere (forbidden start states, transitions, emissions). A sequence with no
path of nonzero probability gets a log-likelihood or Viterbi score of ``-inf``, zero posteriors and an
arbitrary path, never NaN. Forward, backward and posteriors shift each frame by its largest log alpha
(below), so a state more than ~87 nats (float32; ~708 in float64) below that frame's best counts as
probability 0: exact for the free loops and Gaussian HMMs here, where the likely paths stay near the top,
but a path that only wins later (a chain forced to its end, say) can be lost; the transcript chains of
:mod:`mmnet.models.hmm.chain` are computed in log space throughout for that reason. Viterbi is exact.
All inputs share one floating dtype and device, and the results follow them (CPU or GPU, float32 or
float64).

The recursions run over time in time-major buffers with a handful of batched operations per frame; the
``[B, T, ...]`` results are transposed views of those buffers (not contiguous: use ``reshape`` or
``.contiguous()`` rather than ``view``). The forward step is the max-shifted form
``alpha_t = log(exp(alpha_{t-1} - m) @ A) + m + log b_t``, ``m = max_s alpha_{t-1}(s)``: one matmul per
frame, and exact up to rounding because the largest term of ``exp(alpha_{t-1} - m)`` is 1.
:func:`forward` is differentiable through an adjoint of that recursion (one more pass of the same cost,
no autograd graph over time); the gradient of the log-likelihood is the posterior
(d logL / d log b_t(s) = gamma_t(s), d logL / d log A = expected transition counts), which is how
:func:`posteriors` computes both. :func:`viterbi` maximises over each state's possible predecessors only,
so sparse topologies (left-to-right models, free loops) cost less than dense ones.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["backward", "forward", "posteriors", "viterbi"]


def _check(
    log_start: Tensor, log_trans: Tensor, log_emission: Tensor, lengths: Tensor | None
) -> tuple[Tensor, Tensor | None]:
    """Validate the inputs; return ``lengths [B]`` (long, on the inputs' device) and the frame mask.

    The mask is ``[B, T]`` bool, True on real frames, or None when no sequence is padded.
    """
    if log_emission.dim() != 3:
        raise ValueError(f"log_emission must be [B, T, S], got shape {tuple(log_emission.shape)}")
    batch, frames, states = log_emission.shape
    if batch < 1 or frames < 1 or states < 1:
        raise ValueError(f"log_emission must have B, T, S >= 1, got shape {tuple(log_emission.shape)}")
    if log_start.shape != (states,):
        raise ValueError(f"log_start must be [S] = [{states}], got shape {tuple(log_start.shape)}")
    if log_trans.shape != (states, states):
        raise ValueError(f"log_trans must be [S, S] = [{states}, {states}], got {tuple(log_trans.shape)}")
    if not log_emission.is_floating_point():
        raise ValueError(f"log_emission must be a floating tensor, got {log_emission.dtype}")
    for name, t in (("log_start", log_start), ("log_trans", log_trans)):
        if t.dtype != log_emission.dtype or t.device != log_emission.device:
            raise ValueError(
                f"{name} is {t.dtype} on {t.device}, log_emission is {log_emission.dtype} on "
                f"{log_emission.device}: they must match"
            )
    device = log_emission.device
    if lengths is None:
        return torch.full((batch,), frames, dtype=torch.long, device=device), None
    if lengths.shape != (batch,) or lengths.is_floating_point() or lengths.is_complex():
        raise ValueError(
            f"lengths must be an integer tensor [B] = [{batch}], got {lengths.dtype} {lengths.shape}"
        )
    lengths = lengths.to(device=device, dtype=torch.long)
    low, high = int(lengths.min()), int(lengths.max())
    if low < 1 or high > frames:
        raise ValueError(f"lengths must lie in [1, T] = [1, {frames}], got values in [{low}, {high}]")
    if low == frames:
        return lengths, None
    return lengths, torch.arange(frames, device=device) < lengths[:, None]


def _time_major(log_emission: Tensor, mask: Tensor | None) -> Tensor:
    """The emissions as a ``[T, B, S]`` view (no copy unless padding must be set to 0 to stay finite)."""
    if mask is not None:
        log_emission = log_emission.masked_fill(~mask[..., None], 0.0)
    return log_emission.transpose(0, 1)


def _batch_major(values: Tensor, mask: Tensor | None, fill: float) -> Tensor:
    """Time-major ``values [T, B, ...]`` as a ``[B, T, ...]`` view, padding set to ``fill`` in place."""
    out = values.transpose(0, 1)
    if mask is not None:
        out.masked_fill_(~mask.view(*mask.shape, *([1] * (out.dim() - 2))), fill)
    return out


def _last_frames(values: Tensor, lengths: Tensor) -> Tensor:
    """``values[lengths[b] - 1, b]`` for each ``b``: ``[B, S]`` from time-major ``[T, B, S]``."""
    return values[lengths - 1, torch.arange(values.shape[1], device=values.device)]


def _forward_scan(
    log_start: Tensor, log_trans: Tensor, lb: Tensor, keep: bool
) -> tuple[Tensor, Tensor | None, Tensor | None]:
    """Run the forward recursion on time-major emissions ``lb [T, B, S]``.

    Returns ``alpha [T, B, S]`` (log alpha) and, when ``keep``, what the adjoint needs: ``p [T - 1, B, S]``,
    ``p[t] = exp(alpha[t] - max_s alpha[t])``, and ``q_inv [T - 1, B, S]``, the inverse of ``q = p[t] @ A``
    (0 where ``q`` is 0, clamped to the dtype's largest value).
    """
    frames, batch, states = lb.shape
    trans = log_trans.exp()
    alpha = lb.new_empty(lb.shape)
    torch.add(lb[0], log_start, out=alpha[0])
    p_all = lb.new_empty(frames - 1, batch, states) if keep else None
    q_all = lb.new_empty(frames - 1, batch, states) if keep else None
    if keep:
        ps, qs = p_all.unbind(0), q_all.unbind(0)
    else:  # one scratch pair, reused every frame
        ps, qs = [lb.new_empty(batch, states)] * (frames - 1), [lb.new_empty(batch, states)] * (frames - 1)
    shift = lb.new_empty(batch, 1)
    lowest = torch.finfo(lb.dtype).min  # a row of -inf (no path) shifts by a finite value: exp gives 0
    alpha_t, lb_t = alpha.unbind(0), lb.unbind(0)
    for t in range(1, frames):
        prev, p_t, q_t = alpha_t[t - 1], ps[t - 1], qs[t - 1]
        torch.amax(prev, dim=1, keepdim=True, out=shift)
        shift.clamp_(min=lowest)
        torch.sub(prev, shift, out=p_t).exp_()
        torch.mm(p_t, trans, out=q_t)
        torch.log(q_t, out=alpha_t[t]).add_(shift).add_(lb_t[t])
    if not keep:
        return alpha, None, None
    positive = q_all > 0
    q_inv = torch.where(positive, q_all.where(positive, 1.0).reciprocal(), 0.0)
    return alpha, p_all, q_inv.clamp_(max=torch.finfo(lb.dtype).max)


def _adjoint(trans: Tensor, p: Tensor, q_inv: Tensor, grad: Tensor) -> tuple[Tensor, Tensor]:
    """Back-propagate ``grad [T, B, S]`` (d loss / d alpha, direct terms) through the forward recursion.

    Returns ``total [T, B, S]`` (d loss / d alpha[t] including every later frame; equal to
    d loss / d log b_t) and ``r [T - 1, B, S]`` with ``r[t - 1] = total[t] / q_t``, from which
    d loss / d log A = A * sum_t p[t - 1]^T @ r[t - 1].
    """
    frames = grad.shape[0]
    total = grad.new_empty(grad.shape)
    total[-1] = grad[-1]
    r = torch.empty_like(p)
    spread = grad.new_empty(grad.shape[1:])
    trans_t = trans.T
    total_t, grad_t, r_t, p_t, q_inv_t = (x.unbind(0) for x in (total, grad, r, p, q_inv))
    for t in range(frames - 1, 0, -1):
        torch.mul(total_t[t], q_inv_t[t - 1], out=r_t[t - 1])
        torch.mm(r_t[t - 1], trans_t, out=spread)
        torch.addcmul(grad_t[t - 1], p_t[t - 1], spread, out=total_t[t - 1])
    return total, r


def _final_weights(alpha: Tensor, lengths: Tensor, log_likelihood: Tensor) -> Tensor:
    """d logL / d alpha at each sequence's last frame: ``softmax(alpha_last) [B, S]``, 0 where logL = -inf."""
    weights = (_last_frames(alpha, lengths) - log_likelihood[:, None]).exp()
    return weights.where(torch.isfinite(log_likelihood)[:, None], 0.0)


class _Forward(torch.autograd.Function):
    """Forward algorithm with an adjoint backward pass (see the module docstring)."""

    @staticmethod
    def forward(ctx, log_start, log_trans, log_emission, lengths, mask):
        lb = _time_major(log_emission, mask)
        keep = any(ctx.needs_input_grad[:3])
        alpha, p, q_inv = _forward_scan(log_start, log_trans, lb, keep)
        log_likelihood = torch.logsumexp(_last_frames(alpha, lengths), dim=-1)
        if keep:
            ctx.set_materialize_grads(False)
            ctx.mask = mask
            weights = _final_weights(alpha, lengths, log_likelihood)
            ctx.save_for_backward(log_trans.exp(), p, q_inv, weights, lengths)
        return _batch_major(alpha, mask, float("-inf")), log_likelihood

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_alpha, grad_log_likelihood):
        trans, p, q_inv, weights, lengths = ctx.saved_tensors
        if grad_alpha is None:
            grad = p.new_zeros(p.shape[0] + 1, *p.shape[1:])
        else:  # a private copy (written below); padding entries are constants, so get no gradient
            grad = grad_alpha.transpose(0, 1).clone(memory_format=torch.contiguous_format)
            if ctx.mask is not None:
                grad.masked_fill_(~ctx.mask.T[..., None], 0.0)
        if grad_log_likelihood is not None:
            batch = torch.arange(grad.shape[1], device=grad.device)
            grad[lengths - 1, batch] += grad_log_likelihood[:, None] * weights
        total, r = _adjoint(trans, p, q_inv, grad)
        need_start, need_trans, need_emission = ctx.needs_input_grad[:3]
        grad_start = total[0].sum(0) if need_start else None
        grad_trans = None
        if need_trans:
            states = trans.shape[0]
            grad_trans = trans * (p.reshape(-1, states).T @ r.reshape(-1, states))
        grad_emission = total.transpose(0, 1) if need_emission else None
        return grad_start, grad_trans, grad_emission, None, None


def forward(
    log_start: Tensor, log_trans: Tensor, log_emission: Tensor, lengths: Tensor | None = None
) -> tuple[Tensor, Tensor]:
    """Forward algorithm: ``log alpha_t(s) = log p(O_1..O_t, q_t = s)`` and the log-likelihood.

    Differentiable (autograd) with respect to all three model inputs through both outputs, once; padding
    frames get no gradient. Train a neural HMM by minimising ``-log_likelihood``.

    Args:
        log_start: ``[S]`` log initial probabilities.
        log_trans: ``[S, S]`` log transition probabilities, row = from state.
        log_emission: ``[B, T, S]`` log emission densities.
        lengths: ``[B]`` sequence lengths in frames, or None for all ``T``.

    Returns:
        ``log_alpha [B, T, S]`` (``-inf`` on padding) and ``log_likelihood [B]``,
        ``log p(O_1..O_lengths[b])`` in nats.

    Raises:
        ValueError: on mismatched shapes, dtypes or devices, or lengths outside ``[1, T]``.
    """
    lengths, mask = _check(log_start, log_trans, log_emission, lengths)
    return _Forward.apply(log_start, log_trans, log_emission, lengths, mask)


def backward(
    log_start: Tensor, log_trans: Tensor, log_emission: Tensor, lengths: Tensor | None = None
) -> Tensor:
    """Backward algorithm: ``log beta_t(s) = log p(O_t+1..O_len | q_t = s)``; not differentiable.

    ``log_start`` is not used by the recursion; it is taken (and checked) so that every function of this
    module has the same arguments.

    Args:
        log_start, log_trans, log_emission, lengths: as for :func:`forward`.

    Returns:
        ``log_beta [B, T, S]``: 0 at ``t = lengths[b] - 1``, ``-inf`` on padding.

    Raises:
        ValueError: on mismatched shapes, dtypes or devices, or lengths outside ``[1, T]``.
    """
    lengths, mask = _check(log_start, log_trans, log_emission, lengths)
    with torch.no_grad():
        lb = _time_major(log_emission, mask)
        frames, batch, states = lb.shape
        trans_t = log_trans.exp().T
        beta = lb.new_empty(lb.shape)
        beta[-1] = 0.0
        last = torch.arange(frames, device=lb.device)[:, None, None] == (lengths - 1)[:, None]
        v, q, shift = lb.new_empty(batch, states), lb.new_empty(batch, states), lb.new_empty(batch, 1)
        lowest = torch.finfo(lb.dtype).min
        beta_t, lb_t = beta.unbind(0), lb.unbind(0)
        for t in range(frames - 2, -1, -1):
            torch.add(lb_t[t + 1], beta_t[t + 1], out=v)
            torch.amax(v, dim=1, keepdim=True, out=shift)
            shift.clamp_(min=lowest)
            v.sub_(shift).exp_()
            torch.mm(v, trans_t, out=q)
            torch.log(q, out=beta_t[t]).add_(shift).masked_fill_(last[t], 0.0)
        return _batch_major(beta, mask, float("-inf"))


def posteriors(
    log_start: Tensor, log_trans: Tensor, log_emission: Tensor, lengths: Tensor | None = None
) -> tuple[Tensor, Tensor, Tensor]:
    """Forward-backward posteriors, the E-step of Baum-Welch; not differentiable.

    Args:
        log_start, log_trans, log_emission, lengths: as for :func:`forward`.

    Returns:
        ``gamma [B, T, S]``: ``p(q_t = s | O)`` (0 on padding; rows sum to 1 on real frames),
        ``xi_sum [B, S, S]``: ``sum_t p(q_t = i, q_t+1 = j | O)`` over each sequence's own frames (expected
        transition counts), and ``log_likelihood [B]`` as from :func:`forward`. A sequence with no path
        (log-likelihood ``-inf``) gets zero ``gamma`` and ``xi_sum``.

    Raises:
        ValueError: on mismatched shapes, dtypes or devices, or lengths outside ``[1, T]``.
    """
    lengths, mask = _check(log_start, log_trans, log_emission, lengths)
    with torch.no_grad():
        lb = _time_major(log_emission, mask)
        alpha, p, q_inv = _forward_scan(log_start, log_trans, lb, keep=True)
        log_likelihood = torch.logsumexp(_last_frames(alpha, lengths), dim=-1)
        grad = lb.new_zeros(lb.shape)
        grad[lengths - 1, torch.arange(lb.shape[1], device=lb.device)] = _final_weights(
            alpha, lengths, log_likelihood
        )
        trans = log_trans.exp()
        gamma, r = _adjoint(trans, p, q_inv, grad)
        xi_sum = trans * torch.bmm(p.permute(1, 2, 0), r.transpose(0, 1))
        return _batch_major(gamma, mask, 0.0), xi_sum, log_likelihood


def _predecessors(log_trans: Tensor) -> tuple[Tensor, Tensor]:
    """The possible predecessors of every state: ``index [K, S]`` long and ``log_trans [K, S]``.

    ``K`` is the largest in-degree (finite entries of a column); column ``j`` lists the predecessors of
    ``j`` in ascending order, padded with forbidden (``-inf``) ones. A free loop of 3-state left-to-right
    models has ``K = L + 1`` of ``S = 3 L``; a dense matrix has ``K = S`` and ``index[k, j] = k``.
    """
    allowed = log_trans > float("-inf")
    k = max(int(allowed.sum(0).max()), 1)
    index = torch.argsort((~allowed).to(torch.int32), dim=0, stable=True)[:k]
    return index, log_trans.gather(0, index)


def _pairwise_max_steps(x: Tensor) -> list[tuple[Tensor, Tensor, Tensor]]:
    """``(out, a, b)`` views of ``x [K, ...]`` such that ``torch.maximum(a, b, out=out)`` for each in turn
    leaves ``x.amax(0)`` in ``x[0]`` (halving ``K`` each time, in place, on contiguous blocks).

    The views are made once per call, not once per frame.
    """
    steps, n = [], x.shape[0]
    while n > 1:
        half = n // 2
        steps.append((x[:half], x[:half], x[n - half : n]))
        n -= half
    return steps


def viterbi(
    log_start: Tensor, log_trans: Tensor, log_emission: Tensor, lengths: Tensor | None = None
) -> tuple[Tensor, Tensor]:
    """Most likely state path of each sequence (max-product recursion); not differentiable.

    The recursion runs state-major (``[S, B]`` per frame, so that gathering predecessors copies whole
    rows) and maximises over each state's possible predecessors only (``[K, S, B]`` per frame, ``K`` the
    largest in-degree: sparse topologies such as left-to-right models and free loops cost less than
    ``S x S``), without backpointers; the backtrack then recovers, frame by frame and for the whole batch
    at once, the best predecessor of the state chosen on the path only. Ties go to the lowest state index.

    Args:
        log_start, log_trans, log_emission, lengths: as for :func:`forward`.

    Returns:
        ``paths [B, T]`` long state indices (-1 on padding) and ``scores [B]``, the log-probability of each
        best path jointly with its observations (``-inf``, with an arbitrary path, where none exists).

    Raises:
        ValueError: on mismatched shapes, dtypes or devices, or lengths outside ``[1, T]``.
    """
    lengths, mask = _check(log_start, log_trans, log_emission, lengths)
    with torch.no_grad():
        if mask is not None:
            log_emission = log_emission.masked_fill(~mask[..., None], 0.0)
        lb = log_emission.permute(1, 2, 0).contiguous()  # [T, S, B]
        frames, states, batch = lb.shape
        index, log_into = _predecessors(log_trans)
        k = index.shape[0]
        delta = lb.new_empty(lb.shape)
        torch.add(lb[0], log_start[:, None], out=delta[0])
        candidates = lb.new_empty(k, states, batch)
        steps, best = _pairwise_max_steps(candidates), candidates[0]
        gathered, index_flat, log_into_flat = (
            candidates.view(-1, batch),
            index.reshape(-1),
            log_into.reshape(-1, 1),
        )
        log_trans_3d = log_trans.unsqueeze(2)
        delta_t, lb_t = delta.unbind(0), lb.unbind(0)
        for t in range(1, frames):
            if k == states:  # dense: every state precedes every state, no gather needed
                torch.add(delta_t[t - 1].unsqueeze(1), log_trans_3d, out=candidates)
            else:
                torch.index_select(delta_t[t - 1], 0, index_flat, out=gathered).add_(log_into_flat)
            for out, a, b in steps:
                torch.maximum(a, b, out=out)
            torch.add(best, lb_t[t], out=delta_t[t])
        batch_index = torch.arange(batch, device=lb.device)
        scores, final = delta[lengths - 1, :, batch_index].max(dim=-1)

        index_t, log_into_t = index.T.contiguous(), log_into.T.contiguous()  # [S, K]: predecessors of j
        ends = set((lengths - 1).tolist())  # frames where some sequence ends: its path starts there
        last = torch.arange(frames, device=lb.device)[:, None] == (lengths - 1)
        paths = torch.empty(frames, batch, dtype=torch.long, device=lb.device)
        paths[-1] = final
        paths_t = paths.unbind(0)
        for t in range(frames - 2, -1, -1):
            before = index_t.index_select(0, paths_t[t + 1])  # [B, K] candidate predecessors
            score = delta_t[t].T.gather(1, before).add_(log_into_t.index_select(0, paths_t[t + 1]))
            torch.gather(before, 1, score.argmax(dim=1, keepdim=True), out=paths_t[t].unsqueeze(1))
            if t in ends:
                torch.where(last[t], final, paths_t[t], out=paths_t[t])
        return _batch_major(paths, mask, -1), scores
