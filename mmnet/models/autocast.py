"""The autocast state of a forward pass, for the hand-written backwards (`mmnet.models.gru`,
`mmnet.models.tt`): autograd runs a ``torch.autograd.Function``'s backward outside any autocast region,
so under mixed precision (``trainer=gpu``'s bf16-mixed, bfloat16 autocast on a CPU) its products would
meet a float32 operand and a bfloat16 one (the TT map's float32 frames and the bfloat16 gradient of its
first cores' output). Run under the forward's state, the backward's products cast as the forward's did
and as autograd's own backward of those products would."""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable

import torch

__all__ = ["autocast_like", "autocast_state", "under_forward_autocast"]


def autocast_state(device_type: str) -> tuple[str, bool, torch.dtype]:
    """``(device_type, enabled, dtype)`` of the autocast region the caller runs in."""
    return device_type, torch.is_autocast_enabled(device_type), torch.get_autocast_dtype(device_type)


def autocast_like(state: tuple[str, bool, torch.dtype]) -> contextlib.AbstractContextManager:
    """An autocast region with ``state`` (from :func:`autocast_state`); nothing where it was off."""
    device_type, enabled, dtype = state
    return torch.autocast(device_type, dtype=dtype) if enabled else contextlib.nullcontext()


def under_forward_autocast(backward: Callable) -> Callable:
    """A ``torch.autograd.Function.backward(ctx, *grads)`` run under ``ctx.autocast``, the state its forward
    saved with :func:`autocast_state`."""

    @functools.wraps(backward)
    def in_state(ctx, *grads):
        with autocast_like(ctx.autocast):
            return backward(ctx, *grads)

    return in_state
