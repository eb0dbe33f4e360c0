"""Fusions: from per-modality encoder features to class logits, one interface, chosen by config.

Every fusion is built as ``cls(in_features: dict[str, int], n_classes: int, **options)`` (modality name ->
encoder ``out_features``) and called as ``fusion(features, present=None) -> [B, n_classes]`` raw logits
(no softmax: the loss applies it). ``features`` maps modality -> ``[B, D_m]``; a modality is missing for
an example when its key is absent or ``present[m]`` is ``False`` (a bool for the batch, or a bool
``[B]`` tensor per example). A missing modality's values never reach the output, so a model trained on
three modalities can be evaluated with one removed. Every example needs at least one modality.

Common options: ``modality_dropout`` (training only: each modality of each example is dropped with this
probability, never all of an example's modalities) and ``dropout``.

- ``early``: :class:`EarlyFusion`, concatenated features (zeros for a missing one) -> MLP;
- ``late``: :class:`LateFusion`, per-modality classifiers, probabilities combined by mean, product or
  learned weights;
- ``learned``: :class:`LearnedFusion`, the paper's fusion layer;
- ``gated``: :class:`GatedFusion`, softmax gates over present modalities (not in the paper);
- ``single``: :class:`LinearHead`, a linear classifier over exactly one modality.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch
from torch import nn
from torch.nn import functional as F

from mmnet.errors import ConfigError

__all__ = ["FUSIONS", "EarlyFusion", "Fusion", "GatedFusion", "LateFusion", "LearnedFusion", "LinearHead"]

Present = Mapping[str, "bool | torch.Tensor"]


class Fusion(nn.Module):
    """Base class: checks inputs, builds the ``[B, n_modalities]`` presence mask, drops modalities.

    Args:
        in_features: modality -> feature width ``D_m``; its order is the order of concatenations.
        n_classes: number of classes (logit width).
        dropout: dropout probability, where each fusion says.
        modality_dropout: probability, in training, of dropping each modality of each example.
    """

    def __init__(
        self,
        in_features: Mapping[str, int],
        n_classes: int,
        dropout: float = 0.0,
        modality_dropout: float = 0.0,
    ) -> None:
        super().__init__()
        if not in_features or any(int(d) != d or d < 1 for d in in_features.values()):
            raise ValueError(
                f"in_features must map at least one modality to a positive width, got {dict(in_features)}"
            )
        if int(n_classes) != n_classes or n_classes < 1:
            raise ValueError(f"n_classes must be a positive integer, got {n_classes!r}")
        for name, p in (("dropout", dropout), ("modality_dropout", modality_dropout)):
            if not 0.0 <= float(p) < 1.0:
                raise ValueError(f"{name} must be in [0, 1), got {p!r}")
        self.in_features = {str(m): int(d) for m, d in in_features.items()}
        self.modalities = list(self.in_features)
        self.n_classes = int(n_classes)
        self.modality_dropout = float(modality_dropout)
        self.dropout = nn.Dropout(float(dropout))

    def presence(self, features: Mapping[str, torch.Tensor], present: Present | None = None) -> torch.Tensor:
        """The bool ``[B, n_modalities]`` mask of what each example uses, after modality dropout.

        Raises:
            ValueError: for an unknown modality, a feature of the wrong shape, or an example left with no
                modality.
        """
        unknown = sorted(set(features) - set(self.modalities)) + sorted(
            set(present or {}) - set(self.modalities)
        )
        if unknown:
            raise ValueError(f"unknown modalities {unknown}: this fusion was built for {self.modalities}")
        given = [m for m in self.modalities if m in features]
        if not given:
            raise ValueError(f"no features given; expected some of {self.modalities}")
        batch = features[given[0]].shape[0]
        device = features[given[0]].device
        columns = []
        for m in self.modalities:
            if m not in features:
                columns.append(torch.zeros(batch, dtype=torch.bool, device=device))
                continue
            f = features[m]
            if f.ndim != 2 or f.shape != (batch, self.in_features[m]):
                raise ValueError(
                    f"features[{m!r}] must be [{batch}, {self.in_features[m]}], got {list(f.shape)}"
                )
            flag = True if present is None else present.get(m, True)
            flag = torch.as_tensor(flag, dtype=torch.bool, device=device)
            if flag.ndim > 1 or (flag.ndim == 1 and flag.shape[0] != batch):
                raise ValueError(f"present[{m!r}] must be a bool or a bool [{batch}], got {list(flag.shape)}")
            columns.append(flag.expand(batch))
        mask = torch.stack(columns, dim=1)
        if not bool(mask.any(dim=1).all()):
            raise ValueError("every example needs at least one present modality")
        if self.training and self.modality_dropout > 0:
            keep = mask & (torch.rand(mask.shape, device=device) >= self.modality_dropout)
            empty = ~keep.any(dim=1)
            if bool(empty.any()):
                rows = empty.nonzero().squeeze(1)
                keep[rows, torch.multinomial(mask[rows].float(), 1).squeeze(1)] = True
            mask = keep
        return mask

    def masked(self, features: Mapping[str, torch.Tensor], mask: torch.Tensor) -> dict[str, torch.Tensor]:
        """Every modality's ``[B, D_m]`` features, in order, zero where missing (by ``torch.where``, so
        not even a missing modality's NaN or inf leaks)."""
        out = {}
        for i, m in enumerate(self.modalities):
            if m in features:
                out[m] = torch.where(mask[:, i, None], features[m], 0.0)
            else:
                out[m] = mask.new_zeros(mask.shape[0], self.in_features[m], dtype=self._dtype())
        return out

    def _dtype(self) -> torch.dtype:
        return next(self.parameters()).dtype


class _PerModalityHeads(Fusion):
    """A fusion with one ``Linear(D_m, n_classes)`` head per modality (on dropped-out features)."""

    def __init__(self, in_features, n_classes, dropout=0.0, modality_dropout=0.0) -> None:
        super().__init__(in_features, n_classes, dropout, modality_dropout)
        self.heads = nn.ModuleDict({m: nn.Linear(d, self.n_classes) for m, d in self.in_features.items()})

    def per_modality_logits(self, features: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Each given modality's own ``[B, n_classes]`` scores, for single-modality reports."""
        unknown = sorted(set(features) - set(self.modalities))
        if unknown:
            raise ValueError(f"unknown modalities {unknown}: this fusion was built for {self.modalities}")
        return {m: self.heads[m](self.dropout(f)) for m, f in features.items()}

    def _head_outputs(self, features, mask) -> torch.Tensor:
        """``[B, n_modalities, n_classes]`` head outputs, zero where a modality is missing."""
        outs = [self.heads[m](self.dropout(f)) for m, f in self.masked(features, mask).items()]
        return torch.where(mask[:, :, None], torch.stack(outs, dim=1), 0.0)


class EarlyFusion(Fusion):
    """Concatenate the modalities' features (zeros for a missing one), then an MLP.

    ``Linear(sum D_m, hidden) -> ReLU -> Dropout -> Linear(hidden, n_classes)``; ``hidden=None`` gives a
    linear classifier on the (dropped-out) concatenation.
    """

    def __init__(
        self,
        in_features: Mapping[str, int],
        n_classes: int,
        hidden: int | None = 256,
        dropout: float = 0.0,
        modality_dropout: float = 0.0,
    ) -> None:
        super().__init__(in_features, n_classes, dropout, modality_dropout)
        width = sum(self.in_features.values())
        if hidden is None:
            self.mlp = nn.Sequential(self.dropout, nn.Linear(width, self.n_classes))
        else:
            if int(hidden) != hidden or hidden < 1:
                raise ValueError(f"hidden must be a positive integer or None, got {hidden!r}")
            self.mlp = nn.Sequential(
                nn.Linear(width, int(hidden)), nn.ReLU(), self.dropout, nn.Linear(int(hidden), self.n_classes)
            )

    def forward(self, features: Mapping[str, torch.Tensor], present: Present | None = None) -> torch.Tensor:
        mask = self.presence(features, present)
        return self.mlp(torch.cat(list(self.masked(features, mask).values()), dim=1))


class LateFusion(_PerModalityHeads):
    """Per-modality linear classifiers whose class probabilities are combined over present modalities.

    ``combine``: ``"mean"`` (the mean of the probabilities), ``"product"`` (their product: logits are the
    sum of the log-softmaxes), ``"learned"`` (a mixture of the probabilities with learned softmax weights
    over the present modalities, starting uniform). Returns the log of the combined (for ``"product"``,
    unnormalised) probabilities as logits. ``dropout`` acts on each modality's features.
    """

    COMBINES = ("mean", "product", "learned")

    def __init__(
        self,
        in_features: Mapping[str, int],
        n_classes: int,
        combine: str = "mean",
        dropout: float = 0.0,
        modality_dropout: float = 0.0,
    ) -> None:
        super().__init__(in_features, n_classes, dropout, modality_dropout)
        if combine not in self.COMBINES:
            raise ValueError(f"combine must be one of {list(self.COMBINES)}, got {combine!r}")
        self.combine = combine
        self.weight_logits = nn.Parameter(torch.zeros(len(self.modalities))) if combine == "learned" else None

    def forward(self, features: Mapping[str, torch.Tensor], present: Present | None = None) -> torch.Tensor:
        mask = self.presence(features, present)
        log_probs = F.log_softmax(self._head_outputs(features, mask), dim=-1)
        if self.combine == "product":
            return torch.where(mask[:, :, None], log_probs, 0.0).sum(dim=1)
        if self.combine == "mean":
            log_weights = -torch.log(mask.sum(dim=1, keepdim=True).to(log_probs.dtype)).expand(mask.shape)
        else:
            masked_logits = torch.where(mask, self.weight_logits, -math.inf)
            log_weights = F.log_softmax(masked_logits, dim=1)
        terms = torch.where(mask[:, :, None], log_probs + log_weights[:, :, None], -math.inf)
        return torch.logsumexp(terms, dim=1)


class LearnedFusion(_PerModalityHeads):
    """The paper's fusion layer: per-modality heads -> ReLU -> concatenate -> ReLU -> Linear.

    Each modality's head gives ``n_classes`` scores; a missing modality's block of the concatenation
    (``n_modalities * n_classes``, 60 for the paper's 3 x 20) is zero. ``dropout`` acts on each
    modality's features before its head. ``depth`` hidden layers of ``width`` units (``Linear -> ReLU``)
    before the last linear layer make the fusion an MLP (the paper's open question of how deep the fusion
    should be); ``depth=0`` is the paper's.
    """

    def __init__(
        self,
        in_features: Mapping[str, int],
        n_classes: int,
        dropout: float = 0.0,
        modality_dropout: float = 0.0,
        depth: int = 0,
        width: int = 64,
    ) -> None:
        super().__init__(in_features, n_classes, dropout, modality_dropout)
        if depth < 0 or width < 1:
            raise ConfigError(f"model.fusion.depth must be >= 0 and width >= 1, got {depth} and {width}")
        layers: list[nn.Module] = []
        n_in = len(self.modalities) * self.n_classes
        for _ in range(depth):
            layers += [nn.Linear(n_in, width), nn.ReLU()]
            n_in = width
        self.fuse = (
            nn.Sequential(*layers, nn.Linear(n_in, self.n_classes))
            if layers
            else nn.Linear(n_in, self.n_classes)
        )

    def forward(self, features: Mapping[str, torch.Tensor], present: Present | None = None) -> torch.Tensor:
        mask = self.presence(features, present)
        scores = F.relu(self._head_outputs(features, mask)).flatten(1)
        return self.fuse(F.relu(scores))


class GatedFusion(Fusion):
    """Gated sum of per-modality projections (an extension, not in the paper).

    Each modality is projected to ``width`` (``Linear -> ReLU``) and scored by its own ``Linear(width,
    1)`` gate; the softmax of the scores over the example's present modalities weights the sum of their
    projections, followed by ``Dropout -> Linear(width, n_classes)``. A gate sees only its own modality,
    so removing one modality renormalises the others' weights without changing their scores.
    """

    def __init__(
        self,
        in_features: Mapping[str, int],
        n_classes: int,
        width: int = 256,
        dropout: float = 0.0,
        modality_dropout: float = 0.0,
    ) -> None:
        super().__init__(in_features, n_classes, dropout, modality_dropout)
        if int(width) != width or width < 1:
            raise ValueError(f"width must be a positive integer, got {width!r}")
        self.projections = nn.ModuleDict({m: nn.Linear(d, int(width)) for m, d in self.in_features.items()})
        self.gates = nn.ModuleDict({m: nn.Linear(int(width), 1) for m in self.in_features})
        self.classifier = nn.Linear(int(width), self.n_classes)

    def gate_weights(self, features: Mapping[str, torch.Tensor], mask: torch.Tensor):
        """Projections ``[B, n_modalities, width]`` and gate weights ``[B, n_modalities]`` (0 if missing)."""
        projected = torch.stack(
            [F.relu(self.projections[m](f)) for m, f in self.masked(features, mask).items()],
            dim=1,
        )
        scores = torch.cat([self.gates[m](projected[:, i]) for i, m in enumerate(self.modalities)], dim=1)
        weights = F.softmax(torch.where(mask, scores, -math.inf), dim=1)
        return projected, weights

    def forward(self, features: Mapping[str, torch.Tensor], present: Present | None = None) -> torch.Tensor:
        mask = self.presence(features, present)
        projected, weights = self.gate_weights(features, mask)
        fused = (torch.where(mask[:, :, None], projected, 0.0) * weights[:, :, None]).sum(dim=1)
        return self.classifier(self.dropout(fused))


class LinearHead(_PerModalityHeads):
    """A single-modality model's classifier: ``Dropout -> Linear(D, n_classes)`` over its one modality."""

    def __init__(
        self,
        in_features: Mapping[str, int],
        n_classes: int,
        dropout: float = 0.0,
        modality_dropout: float = 0.0,
    ) -> None:
        if len(in_features) != 1:
            raise ValueError(f"the 'single' fusion takes exactly one modality, got {list(in_features)}")
        super().__init__(in_features, n_classes, dropout, modality_dropout)

    def forward(self, features: Mapping[str, torch.Tensor], present: Present | None = None) -> torch.Tensor:
        mask = self.presence(features, present)
        return self._head_outputs(features, mask)[:, 0]


FUSIONS: dict[str, type[Fusion]] = {
    "early": EarlyFusion,
    "late": LateFusion,
    "learned": LearnedFusion,
    "gated": GatedFusion,
    "single": LinearHead,
}
"""Fusion classes by config name (``model.fusion.name``)."""
