"""Tensor-train (TT) matrices: a dense ``[M, N]`` weight stored as a chain of small cores.

With ``M = m_1 * ... * m_d`` and ``N = n_1 * ... * n_d``, the entry for row ``(i_1, ..., i_d)`` and column
``(j_1, ..., j_d)`` (row-major multi-indices) is ``G_1[:, i_1, j_1, :] @ G_2[:, i_2, j_2, :] @ ... @
G_d[:, i_d, j_d, :]``, each core ``G_k`` of shape ``[r_{k-1}, m_k, n_k, r_k]`` with ``r_0 = r_d = 1``
(Oseledets 2011; Novikov et al., "Tensorizing Neural Networks", 2015). The layer multiplies by that matrix
core by core and never builds it, which is what lets TT-GRU read a 32,400-pixel frame with 17,472 weights.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn
from torch.autograd.function import once_differentiable

from mmnet.models.autocast import autocast_state, under_forward_autocast

__all__ = ["TTLinear", "chain_orders", "factorize", "tt_chain_cost"]


def _positive_ints(name: str, values: Sequence[int]) -> list[int]:
    try:
        out = [int(v) for v in values]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of positive integers, got {values!r}") from None
    if not out or any(v < 1 or v != f for v, f in zip(out, values, strict=True)):
        raise ValueError(f"{name} must be a non-empty sequence of positive integers, got {list(values)!r}")
    return out


def chain_orders(d: int) -> list[tuple[int, ...]]:
    """Every order in which ``d`` chained cores can be contracted into the input one at a time.

    The contracted cores always form a contiguous run (core ``k`` shares a rank index only with cores
    ``k - 1`` and ``k + 1``), so an order is a first core and then, step by step, the core just left or
    just right of the run: ``2 ** (d - 1)`` orders, ``(0, 1, ..., d - 1)`` and its reverse among them.
    """
    orders = []

    def extend(order: tuple[int, ...], lo: int, hi: int) -> None:
        if len(order) == d:
            orders.append(order)
            return
        if lo > 0:
            extend((*order, lo - 1), lo - 1, hi)
        if hi < d - 1:
            extend((*order, hi + 1), lo, hi + 1)

    for first in range(d):
        extend((first,), first, first)
    return orders


def tt_chain_cost(
    in_factors: Sequence[int], out_factors: Sequence[int], ranks: Sequence[int], order: Sequence[int]
) -> int:
    """Work per input row of ``x @ W`` when the cores are contracted in ``order``.

    Counts each step's multiply-adds plus the elements of the tensor it writes: a step that multiplies
    little but writes a large intermediate (a 2-wide core contracted into the full input expands it
    12-fold at the paper's shapes) is slow for its memory traffic, which multiply-adds alone miss.

    Args:
        in_factors, out_factors, ranks: the TT shape (see :class:`TTLinear`).
        order: core indices, one of :func:`chain_orders`.

    Raises:
        ValueError: if ``order`` is not a valid contraction order.
    """
    d = len(in_factors)
    if sorted(order) != list(range(d)):
        raise ValueError(f"order must be a permutation of range({d}), got {list(order)}")
    m, n, r = list(in_factors), list(out_factors), list(ranks)
    lo = hi = order[0]
    written = math.prod(m) // m[lo] * r[lo] * n[lo] * r[lo + 1]
    cost = m[lo] * written + written
    for k in order[1:]:
        if k not in (lo - 1, hi + 1):
            raise ValueError(f"order {list(order)}: core {k} is not next to the cores {lo}..{hi} before it")
        inner = r[k + 1] if k == lo - 1 else r[k]
        lo, hi = min(lo, k), max(hi, k)
        # [inputs left to sum, outputs made, ranks at both ends] after this step
        written = math.prod(m[:lo]) * math.prod(m[hi + 1 :]) * math.prod(n[lo : hi + 1]) * r[lo] * r[hi + 1]
        cost += m[k] * inner * written + written
    return cost


class TTLinear(nn.Module):
    """``y = x @ W + b`` with ``W`` ``[M, N]`` in tensor-train format.

    Args:
        in_factors: ``[m_1, ..., m_d]``, product ``M`` (the input size).
        out_factors: ``[n_1, ..., n_d]``, product ``N`` (the output size).
        ranks: ``[1, r_1, ..., r_{d-1}, 1]``, the TT ranks (length ``d + 1``).
        bias: add a learned ``[N]`` bias (initialised to zero).

    Init: every core entry is drawn from ``N(0, s^2)`` with one ``s`` for all cores. An entry of ``W`` is
    a sum of ``r_1 * ... * r_{d-1}`` uncorrelated products of ``d`` independent core entries, so
    ``Var(W_ij) = (r_1 * ... * r_{d-1}) * s^(2d)``; ``s`` is chosen to make that Glorot's ``2 / (M + N)``.

    The product is taken core by core, in the order (:func:`chain_orders`) that needs the least work
    for these factors (:func:`tt_chain_cost`), held in ``order``; every order gives the same result. For
    the paper's ``[2, 90, 90, 2] -> [18, 6, 6, 6]`` it starts from a 90-wide core, which shrinks the
    input at once, rather than from an end, which would first blow it up 12-fold (about 10x slower on
    CPU).

    Raises:
        ValueError: for factors or ranks that are not positive integers, factor lists of different
            lengths, or ranks of the wrong length or not starting and ending with 1.
    """

    def __init__(
        self,
        in_factors: Sequence[int],
        out_factors: Sequence[int],
        ranks: Sequence[int],
        bias: bool = True,
    ) -> None:
        super().__init__()
        self.in_factors = _positive_ints("in_factors", in_factors)
        self.out_factors = _positive_ints("out_factors", out_factors)
        self.ranks = _positive_ints("ranks", ranks)
        d = len(self.in_factors)
        if len(self.out_factors) != d:
            raise ValueError(
                f"out_factors must have as many factors as in_factors ({d}), got {self.out_factors}"
            )
        if len(self.ranks) != d + 1 or self.ranks[0] != 1 or self.ranks[-1] != 1:
            raise ValueError(
                f"ranks must have length {d + 1} (one more than the factors) and start and end with 1, "
                f"got {self.ranks}"
            )
        self.in_features = math.prod(self.in_factors)
        self.out_features = math.prod(self.out_factors)
        self.cores = nn.ParameterList(
            nn.Parameter(
                torch.empty(self.ranks[k], self.in_factors[k], self.out_factors[k], self.ranks[k + 1])
            )
            for k in range(d)
        )
        self.bias = nn.Parameter(torch.zeros(self.out_features)) if bias else None
        self.order = min(
            chain_orders(d), key=lambda o: tt_chain_cost(self.in_factors, self.out_factors, self.ranks, o)
        )
        self.reset_parameters()

    def reset_parameters(self) -> None:
        d = len(self.in_factors)
        target = 2.0 / (self.in_features + self.out_features)
        std = (target / math.prod(self.ranks[1:-1])) ** (1.0 / (2 * d))
        for core in self.cores:
            nn.init.normal_(core, 0.0, std)
        if self.bias is not None:
            nn.init.zeros_(self.bias)

    @property
    def num_parameters(self) -> int:
        """Weights in the TT cores (the matrix; the bias, ``N`` either way, is not counted)."""
        return sum(core.numel() for core in self.cores)

    @property
    def dense_parameters(self) -> int:
        """Weights of the dense matrix this layer stands for, ``M * N``."""
        return self.in_features * self.out_features

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Args: x: ``[..., M]``. Returns: ``[..., N]``."""
        if x.shape[-1] != self.in_features:
            raise ValueError(
                f"TTLinear expects inputs [..., {self.in_features}] (in_factors {self.in_factors}), "
                f"got {list(x.shape)}"
            )
        lead = x.shape[:-1]
        rows = x.reshape(-1, self.in_features)
        y = self._contract(rows)
        if self.bias is not None:
            y = y + self.bias
        return y.reshape(*lead, self.out_features)

    def _contract(self, x: torch.Tensor) -> torch.Tensor:
        """``x @ W`` for ``x`` ``[B, M]``, one core at a time in ``self.order``.

        The running tensor is ``[B, L, r_left, N, r_right, R]``: ``L`` and ``R`` the input modes left and
        right of the contracted cores (not yet summed), ``N`` the output modes they have made (in order),
        ``r_left`` and ``r_right`` the ranks at the run's two ends.

        Where the cores need gradients and ``x`` does not (TT-GRU's frames), the first two cores go
        through :class:`_FirstTwoCores`, whose backward gives both cores' gradients from one product
        with ``x``; the values are the same either way.
        """
        if len(self.order) > 1 and torch.is_grad_enabled() and not x.requires_grad:
            first, second = self.cores[self.order[0]], self.cores[self.order[1]]
            if first.requires_grad or second.requires_grad:
                t = _FirstTwoCores.apply(x, first, second, self)
                return self._contract_from(t, 2).reshape(x.shape[0], self.out_features)
        return self._contract_from(self._first_step(x), 1).reshape(x.shape[0], self.out_features)

    def _first_step(self, x: torch.Tensor) -> torch.Tensor:
        """The running tensor after the first core of ``self.order``, from ``x`` ``[B, M]``."""
        m, first = self.in_factors, self.order[0]
        left, right = math.prod(m[:first]), math.prod(m[first + 1 :])
        return torch.einsum(
            "blmr,amnc->blancr", x.reshape(x.shape[0], left, m[first], right), self.cores[first]
        )

    def _contract_from(self, t: torch.Tensor, done: int, until: int | None = None) -> torch.Tensor:
        """The running tensor after the first ``until`` cores of ``self.order`` (None: all), from ``t``,
        the one after the first ``done``."""
        m, b = self.in_factors, t.shape[0]
        contracted = self.order[:done]
        lo, hi = min(contracted), max(contracted)
        left, right = math.prod(m[:lo]), math.prod(m[hi + 1 :])
        for k in self.order[done:until]:
            core = self.cores[k]
            rank_in, _, n, rank_out = core.shape
            if k == hi + 1:
                right //= m[k]
                t = t.reshape(b, left, t.shape[2], t.shape[3], rank_in, m[k], right)
                t = torch.einsum("blaNrmR,rmnc->blaNncR", t, core)
                t = t.reshape(b, left, t.shape[2], t.shape[3] * n, rank_out, right)
                hi = k
            else:
                left //= m[k]
                t = t.reshape(b, left, m[k], rank_out, t.shape[3], t.shape[4], right)
                t = torch.einsum("bLmrNcR,amnr->bLanNcR", t, core)
                t = t.reshape(b, left, rank_in, n * t.shape[4], t.shape[5], right)
        return t

    def full_matrix(self) -> torch.Tensor:
        """The dense ``[M, N]`` matrix (for tests and inspection; the forward pass never builds it)."""
        first = self.cores[0]
        w = first.new_ones(1, 1, 1)
        for core in self.cores:
            rows, cols, _ = w.shape
            _, m, n, q = core.shape
            w = torch.einsum("abr,rmnq->ambnq", w, core).reshape(rows * m, cols * n, q)
        return w.reshape(self.in_features, self.out_features)

    def extra_repr(self) -> str:
        return (
            f"in_factors={self.in_factors}, out_factors={self.out_factors}, ranks={self.ranks}, "
            f"bias={self.bias is not None}, order={self.order!r}"
        )


def factorize(n: int, d: int) -> list[int]:
    """``d`` integer factors of ``n``, as balanced as possible, in non-decreasing order.

    Balanced means the largest factor is as small as it can be (ties: the smallest sum), which keeps TT
    cores small: ``factorize(32400, 4) == [12, 12, 15, 15]``. A prime ``n`` gives ``[1, ..., 1, n]``.

    Raises:
        ValueError: if ``n`` or ``d`` is not a positive integer.
    """
    if int(n) != n or int(d) != d or n < 1 or d < 1:
        raise ValueError(f"factorize needs positive integers n and d, got n={n!r}, d={d!r}")
    n, d = int(n), int(d)
    divisors = sorted({f for i in range(1, math.isqrt(n) + 1) if n % i == 0 for f in (i, n // i)})
    best: list[int] | None = None

    def search(rest: int, k: int, low: int, chosen: list[int]) -> None:
        nonlocal best
        if k == 1:
            if rest >= low:
                candidate = [*chosen, rest]
                if best is None or (rest, sum(candidate)) < (best[-1], sum(best)):
                    best = candidate
            return
        for f in divisors:
            if f**k > rest:
                break
            if f >= low and rest % f == 0:
                search(rest // f, k - 1, f, [*chosen, f])

    search(n, d, 1, [])
    return best


class _FirstTwoCores(torch.autograd.Function):
    """The running tensor after the first two cores of a :class:`TTLinear`'s order, for an input that
    needs no gradient; the forward is the layer's own two steps.

    With ``lo`` and ``hi = lo + 1`` the two cores, ``x`` read as ``[B, L, m_lo, m_hi, R]`` and ``g`` the
    gradient of the running tensor ``[B, L, a, n_lo, n_hi, c, R]``, both cores' gradients come from
    ``Y = sum over B, L, R of x * g``, ``[m_lo, m_hi, a, n_lo, n_hi, c]`` (one product over the rows)::

        dG_lo[a, m, i, s] = sum over M, j, c of G_hi[s, M, j, c] * Y[m, M, a, i, j, c]
        dG_hi[s, M, j, c] = sum over m, a, i of G_lo[a, m, i, s] * Y[m, M, a, i, j, c]

    Autograd instead takes the gradient of the tensor between the two steps (12 times the input's size
    at TT-GRU's CPU shapes, written and then reordered) and multiplies it by the input: about 7 ms more
    for a training batch of 5 shake recordings on one thread of the project's CPU (`bench/train_step.py`).
    """

    @staticmethod
    def forward(ctx, x: torch.Tensor, first: torch.Tensor, second: torch.Tensor, layer: TTLinear):
        ctx.save_for_backward(x, first, second)
        ctx.layer = layer
        ctx.autocast = autocast_state(x.device.type)
        return layer._contract_from(layer._first_step(x), 1, 2)

    @staticmethod
    @once_differentiable
    @under_forward_autocast
    def backward(ctx, grad: torch.Tensor):
        x, first, second = ctx.saved_tensors
        layer = ctx.layer
        lo, hi = sorted(layer.order[:2])
        m = layer.in_factors
        core_lo, core_hi = (first, second) if layer.order[0] == lo else (second, first)
        a, _, n_lo, _ = core_lo.shape
        _, _, n_hi, c = core_hi.shape
        b, left, right = x.shape[0], math.prod(m[:lo]), math.prod(m[hi + 1 :])
        x5 = x.reshape(b, left, m[lo], m[hi], right)
        g = grad.reshape(b, left, a, n_lo, n_hi, c, right)
        y = torch.einsum("blmMR,blaijcR->mMaijc", x5, g)
        grad_lo = torch.einsum("sMjc,mMaijc->amis", core_hi, y)
        grad_hi = torch.einsum("amis,mMaijc->sMjc", core_lo, y)
        grad_first, grad_second = (grad_lo, grad_hi) if layer.order[0] == lo else (grad_hi, grad_lo)
        return None, grad_first, grad_second, None
