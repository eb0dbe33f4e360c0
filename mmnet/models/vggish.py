"""VGGish (Hershey et al., ICASSP 2017), the audio baseline of the bottle-contents task, from scratch.

The published architecture on ``96 x 64`` log-mel patches (frames x mel bands, see
:func:`mmnet.data.bottles.features.log_mel_patches`): 3x3 convolutions (stride 1, same padding) with
ReLU and 2x2 max pools, ``conv64 - pool - conv128 - pool - conv256 - conv256 - pool - conv512 - conv512 -
pool`` (to ``512 x 6 x 4``), then fully connected ``4096 - 4096`` with ReLU and a linear 128-d embedding.
The paper fine-tunes the AudioSet-trained VGGish; no weights can be downloaded here, so it is trained
from scratch (He initialisation, zero biases; no batch norm or dropout, as published).

Clips give several patches: each is embedded and the embeddings are averaged over the clip's patches
(the paper does not say how it pools them), then classified as the VGGish AudioSet demo does,
``logits = linear(relu(embedding))``.

``width`` scales every convolution's channels and the two 4096-unit layers (rounded, at least 1); the
128-d embedding is kept. ``width = 1`` (the default) is the published model and the paper's baseline
(72 M parameters, most in the first 4096-unit layer); a CPU smoke run uses e.g. ``width = 1 / 16``.
"""

from __future__ import annotations

import torch
from torch import nn

from mmnet.models.sequence import check_lengths, frame_mask

__all__ = ["VGGish"]

PATCH_SHAPE = (96, 64)
"""Frames x mel bands of an input patch."""
CONV_CHANNELS = ((64,), (128,), (256, 256), (512, 512))
"""Channels of the convolutions of each block; every block ends with a 2x2 max pool."""
HIDDEN = 4096
"""Units of each of the two fully connected layers before the embedding."""
EMBEDDING = 128
"""Size of the embedding."""


def _scaled(units: int, width: float) -> int:
    return max(1, round(units * width))


class VGGish(nn.Module):
    """VGGish embeddings of log-mel patches, averaged per clip, and a linear classifier on them.

    Args:
        n_classes: Classes of the logits.
        width: Multiplier of the channels and the 4096-unit layers; 1 is the published size.

    Raises:
        ValueError: ``n_classes`` is not a positive integer or ``width`` is not positive.
    """

    def __init__(self, n_classes: int, width: float = 1.0) -> None:
        super().__init__()
        if isinstance(n_classes, bool) or int(n_classes) != n_classes or n_classes < 1:
            raise ValueError(f"n_classes must be a positive integer, got {n_classes!r}")
        if not float(width) > 0:
            raise ValueError(f"width must be positive, got {width!r}")
        layers: list[nn.Module] = []
        channels = 1
        for block in CONV_CHANNELS:
            for c in block:
                layers += [nn.Conv2d(channels, _scaled(c, width), 3, padding=1), nn.ReLU()]
                channels = _scaled(c, width)
            layers.append(nn.MaxPool2d(2))
        self.features = nn.Sequential(*layers)
        flat = channels * (PATCH_SHAPE[0] // 16) * (PATCH_SHAPE[1] // 16)
        hidden = _scaled(HIDDEN, width)
        self.embedding = nn.Sequential(
            nn.Flatten(),
            nn.Linear(flat, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, EMBEDDING),
        )
        self.classifier = nn.Linear(EMBEDDING, int(n_classes))
        for module in self.modules():
            if isinstance(module, nn.Conv2d | nn.Linear):
                nn.init.kaiming_normal_(module.weight, nonlinearity="relu")
                nn.init.zeros_(module.bias)

    def embed(self, patches: torch.Tensor) -> torch.Tensor:
        """Args: patches: float ``[M, 96, 64]`` log-mel patches. Returns: ``[M, 128]`` embeddings."""
        return self.embedding(self.features(patches[:, None]))

    def forward(self, x: torch.Tensor, lengths: torch.Tensor | None = None) -> torch.Tensor:
        """Logits of clips of log-mel patches.

        Args:
            x: float ``[B, P, 96, 64]``, patches of each clip (frames x mel bands), padded to ``P``.
            lengths: long ``[B]``, valid patches per clip in ``[1, P]`` (padding patches are ignored);
                ``None``: all ``P``.

        Returns:
            ``[B, n_classes]`` logits (no softmax) of the mean embedding over each clip's valid patches.

        Raises:
            ValueError: ``x`` is not a float ``[B, P, 96, 64]`` tensor, or bad ``lengths``.
        """
        if not isinstance(x, torch.Tensor) or x.ndim != 4 or tuple(x.shape[2:]) != PATCH_SHAPE:
            shape = list(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
            raise ValueError(f"x must be float patches of shape [B, P, 96, 64], got {shape}")
        if not x.is_floating_point():
            raise ValueError(f"x must be a float tensor, got {x.dtype}")
        batch, steps = x.shape[:2]
        lengths = check_lengths(lengths, batch, steps).to(x.device)
        valid = frame_mask(lengths, steps)
        valid_embeddings = self.embed(x[valid])
        embedded = valid_embeddings.new_zeros(batch, steps, EMBEDDING)
        embedded[valid] = valid_embeddings
        pooled = embedded.sum(dim=1) / lengths[:, None].to(embedded.dtype)
        return self.classifier(torch.relu(pooled))
