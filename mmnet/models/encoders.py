"""Per-modality encoders of the ICRA 2019 categorization network (Tatiya & Sinapov).

Contract: every encoder has an ``out_features`` attribute and ``forward(x) -> [B, out_features]``, a
summary of the whole recording. Encoders that are recurrent in time (:class:`TTGRU`,
:class:`VisionTTGRU`) also have ``sequence(x) -> [B, T, out_features]``, the summary after each prefix of
the recording (step ``t`` has seen frames ``0..t`` only), for anytime prediction. The CNNs have no
``sequence``: their receptive fields span the recording, so anytime evaluation feeds them inputs with the
future zeroed (same shape). They split as ``head(conv1(image(x)))``, so that a stream
(`mmnet.predict.stream`) recomputes only the rows of the first convolution that new steps reach. Every
encoder here also has ``truncated(x, keeps) -> [len(keeps), B, out_features]``, ``forward`` of each of an
input's anytime cuts (the task's `~mmnet.tasks.categorize.task.truncate`) computed together.

Layouts (from the datamodule): vision uint8 ``[B, T, 3, H, W]``; audio ``[B, 2, F, Ta]`` (log-mel,
delta); haptic ``[B, J, Th]``. The CNNs were written in Keras on channels-last ``(time, mel, channel)``
and ``(time, joint, 1)`` images; here the same images are ``[B, channel, time, mel]`` and
``[B, 1, time, joint]``, so kernel ``(a, b)`` still means ``a`` along time and ``b`` along mel/joint.

Choices where the paper is silent, taken from its public code unless said otherwise:

- convolutions use 'same' padding (as in the public code; a Keras default 'valid' second haptic
  convolution would fail on its 2-wide joint axis), pooling uses 'valid' windows;
- a pooling window longer than its input (short recordings: 10 audio and haptic steps for 2 frames) is
  shrunk to the input's extent on that axis, stride unchanged, so every input of at least one step
  pools to at least one cell; otherwise the layer is exactly Keras' 'valid' pooling. (The public code
  instead switched pooling by behavior name.)
- dropout is placed where the public code put it (audio: after the first pooling and after both dense
  layers; haptic: after the dense layer), and acts in training mode only: there it never acted.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from scipy.fft import next_fast_len
from torch import nn
from torch.nn import functional as F

from mmnet.models.gru import gru_states, gru_step
from mmnet.models.tt import TTLinear, _positive_ints, factorize

__all__ = ["TTGRU", "AudioCNN", "HapticCNN", "VisionTTGRU"]


def _check_keeps(keeps: Sequence[int], length: int, unit: str) -> None:
    """A ``truncated``'s cut points: each ``k`` of ``keeps`` must lie in ``[1, length]``, the ``unit``
    (frames, rows, steps) of its input."""
    bad = [k for k in keeps if not 1 <= int(k) <= length]
    if bad:
        raise ValueError(f"keeps must lie in [1, {length}] (the {unit} of x), got {bad}")


def _check_dropout(p: float) -> float:
    if not 0.0 <= float(p) < 1.0:
        raise ValueError(f"dropout must be in [0, 1), got {p!r}")
    return float(p)


class TTGRU(nn.Module):
    """GRU whose input-to-hidden map (all three gates) is one :class:`~mmnet.models.tt.TTLinear`.

    Gate equations (``torch.nn.GRU``'s convention, gates in the order r, z, n)::

        [a_r, a_z, a_n] = TT(x_t)                    input map, [B, 3H], one TT matrix
        [c_r, c_z, c_n] = W_h h_{t-1} + b_h          dense hidden-to-hidden map, [B, 3H]
        r = sigmoid(a_r + c_r);  z = sigmoid(a_z + c_z);  n = tanh(a_n + r * c_n)
        h_t = (1 - z) * n + z * h_{t-1},             h_0 = 0

    The factor 3 sits on the first output factor, ``out_factors = [3 * h_1, h_2, ..., h_d]`` (as in Yang
    et al.'s TT-RNN code): the first output index is the slowest, so the contiguous thirds of the ``3H``
    output are the r, z and n gates, and each gate's map is itself a TT matrix with hidden factors
    ``hidden_factors`` that shares cores 2..d with the others and owns a third of core 1.

    Args:
        in_factors: factors of the input size ``M``.
        hidden_factors: factors of the hidden size ``H`` (same count as ``in_factors``).
        ranks: TT ranks, ``[1, ..., 1]`` of length ``d + 1``.
        dropout: dropout on the input map's output ``[B, T, 3H]``, in training mode only.
        bias: biases on both maps.
    """

    def __init__(
        self,
        in_factors: Sequence[int],
        hidden_factors: Sequence[int],
        ranks: Sequence[int],
        dropout: float = 0.0,
        bias: bool = True,
    ) -> None:
        super().__init__()
        hidden_factors = _positive_ints("hidden_factors", hidden_factors)
        self.hidden_size = math.prod(hidden_factors)
        self.out_features = self.hidden_size
        self.input_map = TTLinear(in_factors, [3 * hidden_factors[0], *hidden_factors[1:]], ranks, bias)
        self.in_features = self.input_map.in_features
        self.hidden_map = nn.Linear(self.hidden_size, 3 * self.hidden_size, bias=bias)
        self.dropout = nn.Dropout(_check_dropout(dropout))
        for gate in self.hidden_map.weight.data.chunk(3, dim=0):
            nn.init.orthogonal_(gate)
        if bias:
            nn.init.zeros_(self.hidden_map.bias)

    def sequence(self, x: torch.Tensor) -> torch.Tensor:
        """Args: x: ``[B, T, M]``, ``T >= 1``. Returns: ``[B, T, H]``, the state after each frame."""
        return self.sequence_from_gates(self._input_gates(x))

    def _input_gates(self, x: torch.Tensor) -> torch.Tensor:
        """The input map (with dropout) of every frame of ``x`` ``[B, T, M]``: ``[B, T, 3H]``."""
        if x.ndim != 3 or x.shape[1] < 1 or x.shape[2] != self.in_features:
            raise ValueError(f"TTGRU expects inputs [B, T >= 1, {self.in_features}], got {list(x.shape)}")
        return self.dropout(self.input_map(x))

    def sequence_from_gates(self, gates_x: torch.Tensor) -> torch.Tensor:
        """Args: gates_x: ``[B, T, 3H]``, the input map of each frame. Returns: ``[B, T, H]``, the state
        after each frame, from zeros."""
        return gru_states(gates_x, self.hidden_map.weight, self.hidden_map.bias)

    def step(self, gates_x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """One recurrence: ``gates_x`` ``[B, 3H]`` (the input map of one frame) and the state ``h`` ``[B, H]``
        before it give the state after it, ``[B, H]``. `sequence` is this over the frames, from zeros; a
        stream (`mmnet.predict.stream`) keeps ``h`` between calls."""
        return gru_step(gates_x, self.hidden_map(h), h)[0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Args: x: ``[B, T, M]``. Returns: ``[B, H]``, the state after the last frame."""
        return self.sequence(x)[:, -1]

    def truncated(self, x: torch.Tensor, keeps: Sequence[int]) -> torch.Tensor:
        """``forward`` of ``x`` ``[B, T, M]`` cut after each ``k`` of ``keeps`` (``1 <= k <= T``), its frames
        from ``k`` on replaced by the last kept one, ``x[:, k - 1]``: ``[len(keeps), B, H]``.

        The input map runs once over the ``T`` frames, and the first ``k`` states are those of the whole
        sequence, so only the repeated frame's ``T - k`` steps are run for each ``k``: the same states as
        ``forward`` of each cut input, up to float rounding (the anytime estimates of
        `mmnet.tasks.categorize.task.CategorizeTask.probabilities`)."""
        gates_x = self._input_gates(x)
        steps = x.shape[1]
        _check_keeps(keeps, steps, "frames")
        states = self.sequence_from_gates(gates_x)
        cut = []
        for k in keeps:
            h, last = states[:, k - 1], gates_x[:, k - 1]
            for _ in range(steps - k):
                h = self.step(last, h)
            cut.append(h)
        return torch.stack(cut)


class VisionTTGRU(nn.Module):
    """TT-GRU over raw uint8 video: normalise on device, flatten each frame, run :class:`TTGRU`.

    Frames are flattened channels-last, ``[3, H, W] -> (H, W, 3) -> 3*H*W``, the order in which the
    paper's Keras code flattened its ``(H, W, 3)`` frames, so that the published factorisation
    ``[2, 90, 90, 2]`` splits the pixels exactly as it did there.

    Args:
        frame_shape: ``(3, H, W)`` of one frame.
        in_factors: factors of ``3 * H * W``; ``None``: :func:`~mmnet.models.tt.factorize` it into as many
            factors as ``hidden_factors`` has.
        hidden_factors: factors of the hidden size (paper: ``[6, 6, 6, 6]``).
        ranks: TT ranks (paper: ``[1, 4, 4, 4, 1]``).
        mean, std: per RGB channel, in [0, 1] units: ``x = (pixels / 255 - mean) / std``.
        dropout: :class:`TTGRU` input-map dropout.
    """

    def __init__(
        self,
        frame_shape: Sequence[int] = (3, 90, 120),
        in_factors: Sequence[int] | None = None,
        hidden_factors: Sequence[int] = (4, 4, 4, 4),
        ranks: Sequence[int] = (1, 4, 4, 4, 1),
        mean: Sequence[float] = (0.5, 0.5, 0.5),
        std: Sequence[float] = (0.25, 0.25, 0.25),
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        self.frame_shape = tuple(_positive_ints("frame_shape", frame_shape))
        if len(self.frame_shape) != 3:
            raise ValueError(f"frame_shape must be (channels, H, W), got {list(frame_shape)}")
        channels = self.frame_shape[0]
        size = math.prod(self.frame_shape)
        if in_factors is None:
            in_factors = factorize(size, len(hidden_factors))
        elif math.prod(in_factors) != size:
            raise ValueError(
                f"in_factors {list(in_factors)} multiply to {math.prod(in_factors)}, but a frame of shape "
                f"{list(self.frame_shape)} has {size} values"
            )
        mean_t = torch.as_tensor(mean, dtype=torch.float32).flatten()
        std_t = torch.as_tensor(std, dtype=torch.float32).flatten()
        if mean_t.numel() != channels or std_t.numel() != channels or bool((std_t <= 0).any()):
            raise ValueError(
                f"mean and std must have one value per channel ({channels}), std > 0; "
                f"got mean {mean_t.tolist()}, std {std_t.tolist()}"
            )
        self.register_buffer("mean", mean_t)
        self.register_buffer("std", std_t)
        self.gru = TTGRU(in_factors, hidden_factors, ranks, dropout=dropout)
        self.out_features = self.gru.out_features

    def frames(self, x: torch.Tensor) -> torch.Tensor:
        """Args: x: uint8 ``[B, T, 3, H, W]``. Returns: ``[B, T, 3*H*W]`` normalised, channels-last."""
        if x.dtype != torch.uint8 or x.ndim != 5 or tuple(x.shape[2:]) != self.frame_shape:
            raise ValueError(
                f"vision input must be uint8 [B, T, {', '.join(map(str, self.frame_shape))}], "
                f"got {x.dtype} {list(x.shape)}"
            )
        b, t = x.shape[:2]
        # convert and normalise channels-first (a broadcast over whole H x W planes), then reorder the
        # floats: with freed memory reused (mmnet.tasks.allocator) 1.5x faster than reordering the uint8
        # frames first, and bit for bit the same values
        scale, shift = (1.0 / (255.0 * self.std))[:, None, None], (self.mean / self.std)[:, None, None]
        pixels = x.to(self.mean.dtype).mul_(scale).sub_(shift)
        return pixels.permute(0, 1, 3, 4, 2).reshape(b, t, -1)

    def sequence(self, x: torch.Tensor) -> torch.Tensor:
        """Args: x: uint8 ``[B, T, 3, H, W]``. Returns: ``[B, T, H_hidden]``."""
        return self.gru.sequence(self.frames(x))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Args: x: uint8 ``[B, T, 3, H, W]``. Returns: ``[B, H_hidden]``."""
        return self.gru(self.frames(x))

    def truncated(self, x: torch.Tensor, keeps: Sequence[int]) -> torch.Tensor:
        """Args: x: uint8 ``[B, T, 3, H, W]``; keeps: frames kept, each in ``[1, T]``. Returns:
        ``[len(keeps), B, H_hidden]``, `forward` of ``x`` with the frames after each ``k`` replaced by the
        ``k``-th (`TTGRU.truncated`: one input map for every ``k``)."""
        return self.gru.truncated(self.frames(x), keeps)


def _pool(size: tuple[int, int], kernel: tuple[int, int], stride: tuple[int, int]):
    """Max pooling with 'valid' windows, each window axis shrunk to the input where it is longer.

    Returns:
        The layer and its output ``(time, width)`` for an input of ``size``.
    """
    window = tuple(min(k, s) for k, s in zip(kernel, size, strict=True))
    out = tuple((s - k) // st + 1 for s, k, st in zip(size, window, stride, strict=True))
    return nn.MaxPool2d(window, stride), out


def fft_correlate2d(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
    """``F.conv2d(x, weight, bias)`` (stride 1, no padding: a 'valid' cross-correlation) computed with
    real 2-D FFTs, for a few input channels and a large kernel.

    Each input channel's and each filter's transform (zero-padded to fast lengths at least the input's,
    so that no valid output wraps around) is multiplied, summed over input channels, and transformed
    back. The same values as the direct convolution up to float rounding (relative 1e-6 in float32,
    1e-12 in float64), and the same gradients through autograd.

    Args:
        x: ``[B, C_in, H, W]``.
        weight: ``[C_out, C_in, kh, kw]`` with ``kh <= H``, ``kw <= W``.
        bias: ``[C_out]`` or None.

    Returns:
        ``[B, C_out, H - kh + 1, W - kw + 1]``.
    """
    (height, width), (kh, kw) = x.shape[-2:], weight.shape[-2:]
    size = (next_fast_len(height, real=True), next_fast_len(width, real=True))  # 2^a 3^b 5^c lengths
    spectra = torch.fft.rfft2(x, s=size)  # [B, C_in, h, w']
    filters = torch.fft.rfft2(weight, s=size).conj()  # correlation: the kernel's conjugate spectrum
    product = sum(spectra[:, None, i] * filters[None, :, i] for i in range(x.shape[1]))
    y = torch.fft.irfft2(product, s=size)[..., : height - kh + 1, : width - kw + 1]
    return y if bias is None else y + bias[:, None, None]


class _SameConv2d(nn.Conv2d):
    """Stride-1 convolution with Keras' 'same' padding: the odd extra row or column of an even kernel
    goes after the input, as in TensorFlow (padded explicitly: ``padding="same"`` warns on even kernels).

    ``with_grad``: how to convolve on a CPU while autograd records, the same values up to float rounding
    each way (`bench/train_step.py` measures them against ``"direct"``):

    - ``"direct"``: PyTorch's convolution of the default (NCHW) layout;
    - ``"channels_last"``: of a channels-last copy of the padded input (oneDNN's weight gradient of the
      audio CNN's second convolution over a batch of 5 is faster so);
    - ``"fft"``: :func:`fft_correlate2d`, for the audio CNN's first convolution (2 channels, a 57x6
      kernel), whose forward and weight gradient are 1.5x faster so on the project's CPU.

    Without gradients, or on an accelerator, the direct convolution runs, so that inference, streams and
    exports compute as before.
    """

    WITH_GRAD = ("direct", "channels_last", "fft")

    def __init__(
        self, in_channels: int, out_channels: int, kernel: tuple[int, int], with_grad: str = "direct"
    ) -> None:
        super().__init__(in_channels, out_channels, kernel)
        if with_grad not in self.WITH_GRAD:
            raise ValueError(f"with_grad={with_grad!r}: expected one of {self.WITH_GRAD}")
        (kt, kw) = kernel
        self.same = ((kw - 1) // 2, kw // 2, (kt - 1) // 2, kt // 2)
        self.with_grad = with_grad

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        padded = F.pad(x, self.same)
        if self.with_grad == "direct" or not torch.is_grad_enabled() or padded.device.type != "cpu":
            return super().forward(padded)
        if self.with_grad == "fft":
            return fft_correlate2d(padded, self.weight, self.bias)
        return super().forward(padded.contiguous(memory_format=torch.channels_last))

    def truncated(self, x: torch.Tensor, keeps: Sequence[int]) -> list[torch.Tensor]:
        """``forward`` of ``x`` ``[B, C, T, W]`` with its rows from each ``k`` of ``keeps`` on set to zero
        (``1 <= k <= T``; time on axis 2): one output ``[B, C_out, T, W]`` per ``k``.

        The whole input is convolved once: a cut changes only the outputs whose window reaches row ``k``
        (the ``kt - 1`` rows around it, convolved again from the cut input), and beyond them the window
        holds only zeros, so the output is the bias. The same values as ``forward`` of each cut input up
        to float rounding (the anytime estimates of
        `mmnet.tasks.categorize.task.CategorizeTask.probabilities`)."""
        rows = x.shape[2]
        _check_keeps(keeps, rows, "rows")
        whole = self(x)
        padded = F.pad(x, self.same)
        before, after = self.same[2], self.same[3]  # padding rows above and below
        window = self.kernel_size[0]
        cuts = []
        for k in keeps:
            if k == rows:
                cuts.append(whole)
                continue
            first, last = max(0, k - after), min(rows, k + before)  # the outputs whose window holds row k
            band = padded[:, :, first : last + window - 1].clone()
            band[:, :, k + before - first :] = 0  # input row k is padded row k + before
            out = whole.clone()
            out[:, :, first:last] = F.conv2d(band, self.weight, self.bias)
            out[:, :, last:] = self.bias[:, None, None]
            cuts.append(out)
        return cuts


def _check_shape(name: str, x: torch.Tensor, shape: tuple[int, ...]) -> None:
    if x.ndim != len(shape) + 1 or tuple(x.shape[1:]) != shape or not x.is_floating_point():
        raise ValueError(
            f"{name} input must be float [B, {', '.join(map(str, shape))}] (the shape it was built for), "
            f"got {x.dtype} {list(x.shape)}"
        )


class AudioCNN(nn.Module):
    """The paper's sound CNN up to its second 256-unit layer (the 20-way layer belongs to the fusion).

    conv 20 @ 57x6 'same' + ReLU, max-pool 4x4 / 4, conv 40 @ 1x3 'same' + ReLU, max-pool 4x4 / 4,
    dense 256 + ReLU, dense 256 + ReLU (kernels: time x mel). At ``[2, 60, 100]`` (grasp) the flattened
    map is 40 x 6 x 3 = 720.

    Args:
        input_shape: ``(channels, F, Ta)`` of one example (``[2, 60, 5T]``); inputs must have it.
        dropout: probability for the three dropout layers (after the first pooling and each dense).
    """

    def __init__(self, input_shape: Sequence[int] = (2, 60, 100), dropout: float = 0.0) -> None:
        super().__init__()
        self.input_shape = tuple(_positive_ints("input_shape", input_shape))
        if len(self.input_shape) != 3:
            raise ValueError(f"AudioCNN input_shape must be (channels, F, Ta), got {list(input_shape)}")
        channels, mel, steps = self.input_shape
        p = _check_dropout(dropout)
        self.conv1 = _SameConv2d(channels, 20, (57, 6), with_grad="fft")
        self.pool1, size = _pool((steps, mel), (4, 4), (4, 4))
        self.conv2 = _SameConv2d(20, 40, (1, 3), with_grad="channels_last")
        self.pool2, size = _pool(size, (4, 4), (4, 4))
        self.fc1 = nn.Linear(40 * size[0] * size[1], 256)
        self.fc2 = nn.Linear(256, 256)
        self.dropout = nn.Dropout(p)
        self.out_features = 256

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Args: x: ``[B, 2, F, Ta]``. Returns: ``[B, 256]``."""
        return self.head(self.conv1(self.image(x)))

    def image(self, x: torch.Tensor) -> torch.Tensor:
        """``[B, 2, F, Ta]`` -> the first convolution's input ``[B, 2, Ta, F]`` (time on axis 2)."""
        _check_shape("audio", x, self.input_shape)
        return x.transpose(2, 3)

    def truncated(self, x: torch.Tensor, keeps: Sequence[int]) -> torch.Tensor:
        """Args: x: ``[B, 2, F, Ta]``; keeps: time steps kept, each in ``[1, Ta]``. Returns:
        ``[len(keeps), B, 256]``, `forward` of ``x`` with the steps from each ``k`` on set to zero (the
        first convolution of the whole input shared by every cut: `_SameConv2d.truncated`)."""
        return torch.stack([self.head(y) for y in self.conv1.truncated(self.image(x), keeps)])

    def head(self, y: torch.Tensor) -> torch.Tensor:
        """Everything after the first convolution: its output ``[B, 20, Ta, F]`` -> ``[B, 256]``."""
        x = self.dropout(self.pool1(F.relu(y)))
        x = self.pool2(F.relu(self.conv2(x))).flatten(1)
        x = self.dropout(F.relu(self.fc1(x)))
        return self.dropout(F.relu(self.fc2(x)))


class HapticCNN(nn.Module):
    """The paper's haptic CNN up to its 1024-unit layer (the 20-way layer belongs to the fusion).

    conv 32 @ 20x5 'same' + ReLU, max-pool 10x1 / 2 (stride 2 on both axes, as the paper and its code
    say), conv 64 @ 1x3 'same' + ReLU, max-pool 10x1 / 2, dense 1024 + ReLU (kernels: time x joint). At
    ``[7, 100]`` (grasp) the flattened map is 64 x 19 x 2 = 2432.

    Args:
        input_shape: ``(J, Th)`` of one example (``[7, 5T]``); inputs must have it.
        dropout: probability for the dropout after the dense layer.
    """

    def __init__(self, input_shape: Sequence[int] = (7, 100), dropout: float = 0.0) -> None:
        super().__init__()
        self.input_shape = tuple(_positive_ints("input_shape", input_shape))
        if len(self.input_shape) != 2:
            raise ValueError(f"HapticCNN input_shape must be (joints, Th), got {list(input_shape)}")
        joints, steps = self.input_shape
        p = _check_dropout(dropout)
        self.conv1 = _SameConv2d(1, 32, (20, 5))
        self.pool1, size = _pool((steps, joints), (10, 1), (2, 2))
        self.conv2 = _SameConv2d(32, 64, (1, 3))
        self.pool2, size = _pool(size, (10, 1), (2, 2))
        self.fc = nn.Linear(64 * size[0] * size[1], 1024)
        self.dropout = nn.Dropout(p)
        self.out_features = 1024

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Args: x: ``[B, J, Th]``. Returns: ``[B, 1024]``."""
        return self.head(self.conv1(self.image(x)))

    def image(self, x: torch.Tensor) -> torch.Tensor:
        """``[B, J, Th]`` -> the first convolution's input ``[B, 1, Th, J]`` (time on axis 2)."""
        _check_shape("haptic", x, self.input_shape)
        return x.transpose(1, 2).unsqueeze(1)

    def truncated(self, x: torch.Tensor, keeps: Sequence[int]) -> torch.Tensor:
        """Args: x: ``[B, J, Th]``; keeps: time steps kept, each in ``[1, Th]``. Returns: ``[len(keeps), B,
        1024]``, `forward` of ``x`` with the steps from each ``k`` on set to zero, the cuts stacked into
        one batch (in eval mode every row is computed alone): the 1024-unit layer's weight, most of the
        work, is read once instead of once per cut (1.3x faster for ten cuts of 5 recordings)."""
        _check_keeps(keeps, x.shape[-1], "steps")
        cuts = x.unsqueeze(0).repeat(len(keeps), *(1,) * x.ndim)
        for cut, k in zip(cuts, keeps, strict=True):
            cut[..., k:] = 0
        return self(cuts.flatten(0, 1)).unflatten(0, (len(keeps), x.shape[0]))

    def head(self, y: torch.Tensor) -> torch.Tensor:
        """Everything after the first convolution: its output ``[B, 32, Th, J]`` -> ``[B, 1024]``."""
        x = self.pool1(F.relu(y))
        x = self.pool2(F.relu(self.conv2(x))).flatten(1)
        return self.dropout(F.relu(self.fc(x)))
