"""Multimodal classifier (an encoder per modality, then a fusion) and its builder from spec + config."""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping, Sequence

import torch
from torch import nn

from mmnet.errors import ConfigError
from mmnet.models.encoders import AudioCNN, HapticCNN, VisionTTGRU
from mmnet.models.fusion import FUSIONS, Present
from mmnet.models.tt import factorize
from mmnet.spec import Spec

__all__ = ["ENCODERS", "MultimodalClassifier", "build_classifier", "factorize"]


class MultimodalClassifier(nn.Module):
    """Run each modality's encoder on its batch entry, then the fusion: ``batch -> [B, n_classes]`` logits.

    Args:
        encoders: modality -> encoder (``forward(x) -> [B, out_features]``).
        fusion: a :mod:`~mmnet.models.fusion` module built for the same modalities, with
            ``in_features[m] == encoders[m].out_features``.

    Raises:
        ValueError: if the encoders and the fusion disagree on modalities or widths.
    """

    def __init__(self, encoders: Mapping[str, nn.Module], fusion: nn.Module) -> None:
        super().__init__()
        if not encoders:
            raise ValueError("MultimodalClassifier needs at least one encoder")
        widths = {m: getattr(e, "out_features", None) for m, e in encoders.items()}
        expected = getattr(fusion, "in_features", widths)
        if dict(expected) != widths:
            raise ValueError(f"the fusion expects features {dict(expected)}, the encoders give {widths}")
        self.encoders = nn.ModuleDict(encoders)
        self.fusion = fusion
        self.modalities = list(encoders)

    def encode(
        self,
        batch: Mapping[str, torch.Tensor],
        modalities: Sequence[str] | None = None,
        features: Mapping[str, torch.Tensor] | None = None,
    ) -> dict[str, torch.Tensor]:
        """Features ``{m: [B, D_m]}`` of the requested modalities (default: all) that ``batch`` or
        ``features`` (encoder outputs computed already, used as they are) holds.

        Raises:
            ValueError: for a modality without an encoder, or a batch holding none of the requested ones.
        """
        names = self.modalities if modalities is None else list(modalities)
        unknown = [m for m in names if m not in self.encoders]
        if unknown:
            raise ValueError(f"no encoder for modalities {unknown}; this model has {self.modalities}")
        given = features or {}
        use = [m for m in names if m in batch or m in given]
        if not use:
            raise ValueError(f"the batch has none of the modalities {names} (it has {sorted(batch)})")
        return {m: given[m] if m in given else self.encoders[m](batch[m]) for m in use}

    def forward(
        self,
        batch: Mapping[str, torch.Tensor],
        modalities: Sequence[str] | None = None,
        present: Present | None = None,
        features: Mapping[str, torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """Logits ``[B, n_classes]``; requested modalities absent from ``batch`` count as missing.

        Args:
            batch: the datamodule's dict (extra keys such as ``label`` are ignored).
            modalities: use only these (e.g. one removed for an ablation); default all.
            present: per-modality masks passed to the fusion (see :mod:`~mmnet.models.fusion`).
            features: encoder outputs computed already (`encode`).
        """
        return self.fusion(self.encode(batch, modalities, features), present)


def _shape(spec: Spec, modality: str, ndim: int, layout: str) -> list[int]:
    shape = list(spec.modalities[modality].shape)
    if len(shape) != ndim:
        raise ValueError(f"spec.modalities[{modality!r}].shape must be {layout}, got {shape}")
    return shape


def _vision(spec: Spec, options: dict) -> nn.Module:
    _, channels, height, width = _shape(spec, "vision", 4, "[T, 3, H, W]")
    dtype = spec.modalities["vision"].dtype
    if dtype != "uint8":
        raise ValueError(f"spec.modalities['vision'].dtype must be 'uint8', got {dtype!r}")
    stats = spec.normalizer.get("vision") or {}
    if stats.get("mean") is None or stats.get("std") is None:
        raise ValueError("spec.normalizer has no vision mean and std (per RGB channel, in [0, 1])")
    mean = torch.as_tensor(stats["mean"]).flatten().tolist()
    std = torch.as_tensor(stats["std"]).flatten().tolist()
    return VisionTTGRU(frame_shape=(channels, height, width), mean=mean, std=std, **options)


def _audio(spec: Spec, options: dict) -> nn.Module:
    return AudioCNN(input_shape=_shape(spec, "audio", 3, "[2, F, Ta]"), **options)


def _haptic(spec: Spec, options: dict) -> nn.Module:
    return HapticCNN(input_shape=_shape(spec, "haptic", 2, "[J, Th]"), **options)


ENCODERS: dict[str, tuple[Callable[[Spec, dict], nn.Module], type[nn.Module], tuple[str, ...]]] = {
    "vision": (_vision, VisionTTGRU, ("frame_shape", "mean", "std")),
    "audio": (_audio, AudioCNN, ("input_shape",)),
    "haptic": (_haptic, HapticCNN, ("input_shape",)),
}
"""modality -> (builder from spec and options, encoder class, constructor arguments taken from the spec)."""


def _options(where: str, cls: type, options: Mapping | None, derived: Sequence[str]) -> dict:
    """``options`` as a dict, checked against ``cls``'s constructor minus the ``derived`` arguments."""
    options = dict(options or {})
    allowed = set(inspect.signature(cls.__init__).parameters) - {"self", *derived}
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise ValueError(f"{where}: unknown option(s) {unknown}; expected some of {sorted(allowed)}")
    return options


def build_classifier(spec: Spec | Mapping, model_cfg: Mapping) -> MultimodalClassifier:
    """Build encoders sized from the datamodule's spec, and the configured fusion.

    Args:
        spec: the datamodule's `~mmnet.spec.Spec` (classes, modality shapes and dtypes, and the vision
            mean/std per RGB channel in [0, 1] in ``normalizer``), or its dict.
        model_cfg: plain mapping with keys
            ``modalities`` (list of names, in fusion order; default: every spec modality with an encoder),
            ``vision`` (``in_factors``: list or ``None`` to :func:`factorize` ``3*H*W`` into
            ``len(hidden_factors)`` factors, ``hidden_factors``, ``ranks``, ``dropout``),
            ``audio`` (``dropout``), ``haptic`` (``dropout``),
            ``fusion`` (``name``: a key of :data:`~mmnet.models.fusion.FUSIONS`, default ``"single"`` for
            one modality and ``"learned"`` otherwise, plus that fusion's options).

    Raises:
        ValueError: naming the key, for an unknown key or option, a modality without an encoder or absent
            from the spec, or an unknown fusion name.
    """
    spec = Spec.from_dict(spec)
    cfg = dict(model_cfg)
    unknown = sorted(set(cfg) - {"modalities", "fusion", *ENCODERS})
    if unknown:
        raise ValueError(
            f"model: unknown key(s) {unknown}; expected some of {sorted({'modalities', 'fusion', *ENCODERS})}"
        )
    classes = list(spec.classes)
    available = dict(spec.modalities)
    names = cfg.get("modalities")
    names = [m for m in available if m in ENCODERS] if names is None else [str(m) for m in names]
    if not names or len(set(names)) != len(names):
        raise ConfigError(f"model.modalities must name distinct modalities, got {names}")
    for m in names:
        if m not in ENCODERS:
            raise ConfigError(f"model.modalities: no encoder for {m!r}; encoders exist for {list(ENCODERS)}")
        if m not in available:
            raise ConfigError(f"model.modalities: {m!r} is not in the data, which has {list(available)}")
    encoders = {}
    for m in names:
        build, cls, derived = ENCODERS[m]
        encoders[m] = build(spec, _options(f"model.{m}", cls, cfg.get(m), derived))
    fusion_cfg = dict(cfg.get("fusion") or {})
    name = fusion_cfg.pop("name", "single" if len(names) == 1 else "learned")
    if name not in FUSIONS:
        raise ConfigError(f"model.fusion.name: unknown fusion {name!r}; expected one of {list(FUSIONS)}")
    fusion_cls = FUSIONS[name]
    options = _options(f"model.fusion ({name})", fusion_cls, fusion_cfg, ("in_features", "n_classes"))
    fusion = fusion_cls({m: e.out_features for m, e in encoders.items()}, len(classes), **options)
    return MultimodalClassifier(encoders, fusion)
