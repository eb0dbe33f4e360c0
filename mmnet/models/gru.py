"""The GRU recurrence over precomputed input gates, with a hand-written backward for training.

``torch.nn.GRU``'s convention (gates in the order r, z, n)::

    [a_r, a_z, a_n] = gates_x[t]                 the input map of frame t, [B, 3H]
    [c_r, c_z, c_n] = h W^T + b                  the hidden-to-hidden map, [B, 3H]
    r = sigmoid(a_r + c_r);  z = sigmoid(a_z + c_z);  n = tanh(a_n + r * c_n)
    h' = n + z * (h - n)

Autograd records about a dozen small operations for each step and replays them backward one by one,
with a ``[3H, H]`` weight-gradient product and its accumulation per step. :func:`gru_states` runs the
same forward operations without recording them, and its backward (:class:`_Recurrence`) walks the steps
back with one product and two multiplications each: every factor that does not depend on the incoming
gradient is computed for all steps at once before the walk, and the weight and bias gradients are one
product and one sum over all steps after it. The states are bit for bit those of :func:`gru_step` applied
step by step; the gradients equal autograd's up to float rounding (`tests/models/test_gru.py`).
"""

from __future__ import annotations

import torch
from torch.autograd.function import once_differentiable
from torch.nn import functional as F

from mmnet.models.autocast import autocast_state, under_forward_autocast

__all__ = ["gru_states", "gru_step", "gru_steps"]


def gru_step(
    gates_x: torch.Tensor, gates_h: torch.Tensor, h: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """One recurrence from both maps' gates.

    Args:
        gates_x: ``[B, 3H]``, the input map of one frame.
        gates_h: ``[B, 3H]``, the hidden-to-hidden map of ``h``.
        h: ``[B, H]``, the state before the frame.

    Returns:
        ``(h', r, z, n)``, each ``[B, H]``: the state after the frame and the three gates.
    """
    a_r, a_z, a_n = gates_x.chunk(3, dim=-1)
    c_r, c_z, c_n = gates_h.chunk(3, dim=-1)
    r = torch.sigmoid(a_r + c_r)
    z = torch.sigmoid(a_z + c_z)
    n = torch.tanh(a_n + r * c_n)
    return n + z * (h - n), r, z, n


def gru_states(gates_x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
    """The states after each frame, from a zero state.

    Args:
        gates_x: ``[B, T, 3H]``, the input map of every frame.
        weight: ``[3H, H]``, the hidden-to-hidden map (``nn.Linear(H, 3H).weight``).
        bias: ``[3H]`` or None.

    Returns:
        ``[B, T, H]``. Where autograd records and an input needs a gradient, through :class:`_Recurrence`;
        otherwise step by step, with the same operations.
    """
    needs_grad = torch.is_grad_enabled() and any(
        t is not None and t.requires_grad for t in (gates_x, weight, bias)
    )
    return _Recurrence.apply(gates_x, weight, bias) if needs_grad else gru_steps(gates_x, weight, bias)


def gru_steps(gates_x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
    """:func:`gru_states` as :func:`gru_step` frame by frame (what autograd records, where it records:
    the written backward's peer in `bench/train_step.py`)."""
    h = gates_x.new_zeros(gates_x.shape[0], weight.shape[1])
    states = []
    for t in range(gates_x.shape[1]):
        h = gru_step(gates_x[:, t], F.linear(h, weight, bias), h)[0]
        states.append(h)
    return torch.stack(states, dim=1)


class _Recurrence(torch.autograd.Function):
    """:func:`gru_states` with the backward written out (module docstring).

    With ``dh`` the gradient reaching ``h'`` (the output's own plus the next step's), the chain rule
    through one step gives the gradients of the pre-activations ``p_r, p_z, p_n``::

        dp_n = dh * (1 - z) * (1 - n^2)
        dp_z = dh * (h - n) * z * (1 - z)
        dp_r = dp_n * c_n * r * (1 - r)

    and then ``d gates_x = [dp_r, dp_z, dp_n]``, ``d gates_h = [dp_r, dp_z, dp_n * r]`` and the state
    before the step gets ``dh * z + d gates_h @ W``. Each ``dp`` is ``dh`` times a factor known from the
    forward pass, so those factors are computed for all steps before the walk back.
    """

    @staticmethod
    def forward(ctx, gates_x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
        batch, steps, three_h = gates_x.shape
        hidden = three_h // 3
        h = gates_x.new_zeros(batch, hidden)
        before, r, z, n, c_n = (gates_x.new_empty(steps, batch, hidden) for _ in range(5))
        states = []
        for t in range(steps):
            before[t] = h
            gates_h = F.linear(h, weight, bias)
            h, r[t], z[t], n[t] = gru_step(gates_x[:, t], gates_h, h)
            c_n[t] = gates_h[:, 2 * hidden :]
            states.append(h)
        ctx.save_for_backward(weight, before, r, z, n, c_n)
        ctx.has_bias = bias is not None
        ctx.autocast = autocast_state(gates_x.device.type)
        return torch.stack(states, dim=1)

    @staticmethod
    @once_differentiable
    @under_forward_autocast
    def backward(ctx, grad_states: torch.Tensor):
        weight, before, r, z, n, c_n = ctx.saved_tensors
        steps, batch, hidden = before.shape
        through_n = (1 - z) * (1 - n * n)  # dp_n / dh
        # d gates_h / dh, per step [B, 3, H]: the r, z and n thirds
        thirds = (through_n * c_n * r * (1 - r), (before - n) * z * (1 - z), through_n * r)
        factors = torch.stack(thirds, dim=2)
        grad_h_gates = torch.empty_like(factors)  # [T, B, 3, H]
        grad_h = torch.empty_like(before)  # dh of every step, [T, B, H]
        grad_states = grad_states.transpose(0, 1)  # [T, B, H]
        carry = torch.zeros_like(before[0])
        for t in reversed(range(steps)):
            dh = torch.add(grad_states[t], carry, out=grad_h[t])
            torch.mul(dh[:, None], factors[t], out=grad_h_gates[t])
            carry = torch.addmm(dh * z[t], grad_h_gates[t].view(batch, 3 * hidden), weight)
        grad_gates_x = grad_h_gates.clone()
        grad_gates_x[:, :, 2] = grad_h * through_n
        flat = grad_h_gates.view(steps * batch, 3 * hidden)
        grad_weight = flat.T @ before.view(steps * batch, hidden)
        grad_bias = flat.sum(0) if ctx.has_bias else None
        return grad_gates_x.view(steps, batch, 3 * hidden).transpose(0, 1), grad_weight, grad_bias
