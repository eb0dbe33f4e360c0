"""Per-frame encoders of padded feature sequences (MFCC frames, object-pose-pair features at 120 Hz).

Contract: every encoder has ``in_features`` and ``out_features``, ``sequence(x, lengths) -> [B, T,
out_features]`` (one output per frame, zeros on padding frames ``t >= lengths[b]``) and ``forward(x,
lengths) -> [B, out_features]`` (the mean of ``sequence`` over each sequence's valid frames). Inputs are
float ``[B, T, in_features]``, ``lengths`` long ``[B]`` with ``1 <= lengths[b] <= T`` (``None``: every
sequence is ``T`` frames long). Padding never reaches a valid frame: a sequence run alone gives the same
outputs as the same sequence padded in a batch (up to floating-point reordering).

Unlike the anytime encoders of :mod:`mmnet.models.encoders`, these see the whole sequence: the
bidirectional GRU reads it both ways and the convolutions are centred (non-causal).
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = [
    "BiGRUEncoder",
    "TemporalConvEncoder",
    "check_lengths",
    "frame_mask",
    "masked_mean",
    "reverse_valid",
]


def check_lengths(lengths: torch.Tensor | None, batch: int, steps: int) -> torch.Tensor:
    """Validate sequence lengths against a padded batch.

    Args:
        lengths: ``[batch]`` integer lengths in frames, each in ``[1, steps]``; ``None``: all ``steps``.
        batch: batch size ``B``.
        steps: padded length ``T`` in frames.

    Returns:
        Long ``[B]`` lengths (on the device of ``lengths``; CPU when ``lengths`` is ``None``).
    """
    if lengths is None:
        return torch.full((batch,), steps, dtype=torch.long)
    if (
        not isinstance(lengths, torch.Tensor)
        or lengths.shape != (batch,)
        or lengths.is_floating_point()
        or lengths.is_complex()
        or lengths.dtype == torch.bool
    ):
        shape = list(lengths.shape) if isinstance(lengths, torch.Tensor) else type(lengths).__name__
        raise ValueError(f"lengths must be an integer tensor of shape [{batch}], got {shape}")
    if batch and (int(lengths.min()) < 1 or int(lengths.max()) > steps):
        raise ValueError(f"lengths must lie in [1, {steps}] (the padded length), got {lengths.tolist()}")
    return lengths.long()


def frame_mask(lengths: torch.Tensor, steps: int) -> torch.Tensor:
    """Args: lengths: long ``[B]``; steps: ``T``. Returns: bool ``[B, T]``, true on valid frames."""
    return torch.arange(steps, device=lengths.device) < lengths[:, None]


def masked_mean(x: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """Args: x: ``[B, T, D]``, zeros on padding; lengths: long ``[B]``. Returns: ``[B, D]`` frame means."""
    return x.sum(dim=1) / lengths.to(device=x.device, dtype=x.dtype)[:, None]


def _check_input(name: str, x: torch.Tensor, in_features: int) -> None:
    if (
        not isinstance(x, torch.Tensor)
        or x.ndim != 3
        or x.shape[2] != in_features
        or not x.is_floating_point()
    ):
        shape = f"{x.dtype} {list(x.shape)}" if isinstance(x, torch.Tensor) else type(x).__name__
        raise ValueError(f"{name} expects float inputs x of shape [B, T, {in_features}], got {shape}")


def _check_positive(name: str, value: int) -> int:
    if isinstance(value, bool) or int(value) != value or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _check_dropout(p: float) -> float:
    if not 0.0 <= float(p) < 1.0:
        raise ValueError(f"dropout must be in [0, 1), got {p!r}")
    return float(p)


def reverse_valid(x: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """Each sequence's valid frames in reverse order, padding left in place.

    Args:
        x: ``[B, T, D]``.
        lengths: long ``[B]`` valid frames, in ``[1, T]``.

    Returns:
        ``[B, T, D]`` with ``out[b, t] = x[b, lengths[b] - 1 - t]`` for ``t < lengths[b]``, ``x[b, t]``
        otherwise. Applying it twice gives ``x`` back.
    """
    steps = torch.arange(x.shape[1], device=x.device)
    lengths = lengths.to(x.device)[:, None]
    index = torch.where(steps < lengths, lengths - 1 - steps, steps)
    return x.gather(1, index[:, :, None].expand_as(x))


class BiGRUEncoder(nn.Module):
    """Stacked (bi)directional GRU; padding frames are never read by a valid frame.

    Each layer runs one unidirectional :class:`torch.nn.GRU` per direction over the padded batch: the
    forward direction reads the padding only after a sequence's valid frames, and the backward direction
    reads each sequence reversed in place (:func:`reverse_valid`), so its padding also comes last. This
    is what a packed bidirectional GRU computes (a test checks it against one), about 4x faster on a CPU
    than packing.

    Args:
        in_features: ``D``, features per frame.
        hidden: hidden units per direction.
        layers: stacked GRU layers.
        dropout: dropout between GRU layers and on the output sequence, in training mode only.
        bidirectional: read each sequence both ways (outputs of both directions concatenated).
    """

    def __init__(
        self,
        in_features: int,
        hidden: int = 128,
        layers: int = 2,
        dropout: float = 0.1,
        bidirectional: bool = True,
    ) -> None:
        super().__init__()
        self.in_features = _check_positive("in_features", in_features)
        hidden = _check_positive("hidden", hidden)
        layers = _check_positive("layers", layers)
        self.dropout = nn.Dropout(_check_dropout(dropout))
        directions = 2 if bidirectional else 1
        sizes = [self.in_features] + [hidden * directions] * (layers - 1)
        self.forward_layers = nn.ModuleList(nn.GRU(size, hidden, batch_first=True) for size in sizes)
        self.backward_layers = nn.ModuleList(
            nn.GRU(size, hidden, batch_first=True) for size in (sizes if bidirectional else [])
        )
        self.out_features = hidden * directions

    def sequence(self, x: torch.Tensor, lengths: torch.Tensor | None = None) -> torch.Tensor:
        """Args: x: ``[B, T, D]``; lengths: ``[B]``. Returns: ``[B, T, out_features]``, zeros on padding."""
        _check_input("BiGRUEncoder", x, self.in_features)
        lengths = check_lengths(lengths, x.shape[0], x.shape[1]).to(x.device)
        valid = frame_mask(lengths, x.shape[1])[:, :, None]
        h = x
        for i, forward in enumerate(self.forward_layers):
            if i:
                h = self.dropout(h)
            outputs = [forward(h)[0]]
            if self.backward_layers:
                backward = self.backward_layers[i](reverse_valid(h, lengths))[0]
                outputs.append(reverse_valid(backward, lengths))
            h = torch.where(valid, torch.cat(outputs, dim=2), 0.0)
        return self.dropout(h)

    def forward(self, x: torch.Tensor, lengths: torch.Tensor | None = None) -> torch.Tensor:
        """Args: x: ``[B, T, D]``; lengths: ``[B]``. Returns: ``[B, out_features]``, valid-frame mean."""
        return masked_mean(self.sequence(x, lengths), check_lengths(lengths, x.shape[0], x.shape[1]))


class _DilatedResidual(nn.Module):
    """``x + dropout(conv_1x1(relu(conv_dilated(x))))`` on ``[B, C, T]``, length-preserving (MS-TCN)."""

    def __init__(self, channels: int, kernel: int, dilation: int, dropout: float) -> None:
        super().__init__()
        self.dilated = nn.Conv1d(
            channels, channels, kernel, padding=dilation * (kernel - 1) // 2, dilation=dilation
        )
        self.pointwise = nn.Conv1d(channels, channels, 1)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.dropout(self.pointwise(torch.relu(self.dilated(x))))


class TemporalConvEncoder(nn.Module):
    """One MS-TCN stage (Farha & Gall 2019) without its classifier: a 1x1 convolution to ``channels``,
    then ``layers`` dilated residual layers with dilations ``1, 2, 4, ...``, centred (non-causal).

    Padding frames are zeroed before every layer, so a valid frame sees exactly the zeros that the
    convolutions' own zero padding would put past the end of a lone sequence. Receptive field:
    ``1 + (kernel - 1) * (2 ** layers - 1)`` frames (61 frames, 0.5 s at 120 Hz, by default).

    Args:
        in_features: ``D``, features per frame.
        channels: feature maps of every layer, also ``out_features``.
        layers: dilated residual layers.
        kernel: odd temporal kernel size in frames (odd keeps the convolutions centred).
        dropout: dropout on each residual branch, in training mode only.
    """

    def __init__(
        self, in_features: int, channels: int = 64, layers: int = 4, kernel: int = 5, dropout: float = 0.1
    ) -> None:
        super().__init__()
        self.in_features = _check_positive("in_features", in_features)
        self.out_features = _check_positive("channels", channels)
        if _check_positive("kernel", kernel) % 2 == 0:
            raise ValueError(f"kernel must be odd to keep the convolutions centred, got {kernel}")
        p = _check_dropout(dropout)
        self.input = nn.Conv1d(self.in_features, channels, 1)
        self.layers = nn.ModuleList(
            _DilatedResidual(channels, kernel, 2**i, p) for i in range(_check_positive("layers", layers))
        )

    def sequence(self, x: torch.Tensor, lengths: torch.Tensor | None = None) -> torch.Tensor:
        """Args: x: ``[B, T, D]``; lengths: ``[B]``. Returns: ``[B, T, channels]``, zeros on padding."""
        _check_input("TemporalConvEncoder", x, self.in_features)
        lengths = check_lengths(lengths, x.shape[0], x.shape[1])
        padding = ~frame_mask(lengths.to(x.device), x.shape[1])[:, None, :]
        h = self.input(x.transpose(1, 2))
        for layer in self.layers:
            h = layer(h.masked_fill(padding, 0.0))
        return h.masked_fill(padding, 0.0).transpose(1, 2)

    def forward(self, x: torch.Tensor, lengths: torch.Tensor | None = None) -> torch.Tensor:
        """Args: x: ``[B, T, D]``; lengths: ``[B]``. Returns: ``[B, channels]``, mean over valid frames."""
        return masked_mean(self.sequence(x, lengths), check_lengths(lengths, x.shape[0], x.shape[1]))
