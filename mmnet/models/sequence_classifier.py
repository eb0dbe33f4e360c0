"""The paper's sound recognition model for bottle contents (section 5.2): MFCC frames -> Bi-GRU -> softmax.

The paper gives the input (21 MFCCs per 15 ms frame) and "a Bi-GRU network and a Softmax classifier",
not the sizes. Chosen here: 2 layers of 128 units per direction (the :class:`BiGRUEncoder` defaults),
the bidirectional outputs averaged over the valid frames, a linear layer to the logits. The softmax is
left to the loss (``cross_entropy`` on the logits) and to prediction.
"""

from __future__ import annotations

import torch
from torch import nn

from mmnet.models.sequence import BiGRUEncoder

__all__ = ["BiGRUClassifier"]


class BiGRUClassifier(nn.Module):
    """Bidirectional GRU over MFCC frames, mean over the valid frames, linear layer to the logits.

    Args:
        n_classes: Classes of the logits (12 contents, 34 content x fill classes).
        in_features: Features per frame (21 MFCCs).
        hidden: GRU units per direction.
        layers: Stacked GRU layers.
        dropout: Dropout between the GRU layers and on their outputs, in training mode only.

    Raises:
        ValueError: a size is not a positive integer or ``dropout`` is not in [0, 1).
    """

    def __init__(
        self, n_classes: int, in_features: int = 21, hidden: int = 128, layers: int = 2, dropout: float = 0.1
    ) -> None:
        super().__init__()
        if isinstance(n_classes, bool) or int(n_classes) != n_classes or n_classes < 1:
            raise ValueError(f"n_classes must be a positive integer, got {n_classes!r}")
        self.encoder = BiGRUEncoder(in_features, hidden=hidden, layers=layers, dropout=dropout)
        self.classifier = nn.Linear(self.encoder.out_features, int(n_classes))

    def forward(self, x: torch.Tensor, lengths: torch.Tensor | None = None) -> torch.Tensor:
        """Logits of padded MFCC sequences.

        Args:
            x: float ``[B, T, in_features]`` frames, padded to ``T``.
            lengths: long ``[B]`` valid frames per sequence in ``[1, T]``; ``None``: all ``T``.

        Returns:
            ``[B, n_classes]`` logits (no softmax).

        Raises:
            ValueError: ``x`` or ``lengths`` of the wrong shape or type.
        """
        return self.classifier(self.encoder(x, lengths))
