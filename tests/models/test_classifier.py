"""build_classifier from a datamodule-like spec: single-modality and fused models train and mask."""

from __future__ import annotations

import copy

import pytest
import torch
from torch.nn import functional as F

from mmnet.models.classifier import MultimodalClassifier, build_classifier
from mmnet.models.encoders import AudioCNN, VisionTTGRU
from mmnet.models.fusion import LearnedFusion
from mmnet.models.tt import factorize

FRAMES, HEIGHT, WIDTH = 3, 6, 8
SPEC = {
    "classes": ["ball", "can", "cup"],
    "resolution": "recording",
    "modalities": {
        "vision": {"shape": [FRAMES, 3, HEIGHT, WIDTH], "dtype": "uint8", "rate_hz": 10.0},
        "audio": {"shape": [2, 60, 5 * FRAMES], "dtype": "float32", "rate_hz": 50.0},
        "haptic": {"shape": [7, 5 * FRAMES], "dtype": "float32", "rate_hz": 50.0},
    },
    # the layout of the datamodule's Normalizer.as_dict()
    "normalizer": {
        "vision": {"mean": [0.4, 0.5, 0.6], "std": [0.2, 0.25, 0.3]},
        "audio": {"mean": [[[0.0]] * 60] * 2, "std": [[[1.0]] * 60] * 2},
        "haptic": {"mean": [[0.0]] * 7, "std": [[1.0]] * 7},
    },
}
VISION = {"in_factors": None, "hidden_factors": [2, 2, 2, 2], "ranks": [1, 2, 2, 2, 1], "dropout": 0.1}
ALL = ["vision", "audio", "haptic"]


def _batch(batch: int = 3) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return {
        "vision": torch.randint(0, 256, (batch, FRAMES, 3, HEIGHT, WIDTH), dtype=torch.uint8, generator=g),
        "audio": torch.randn(batch, 2, 60, 5 * FRAMES, generator=g),
        "haptic": torch.randn(batch, 7, 5 * FRAMES, generator=g),
        "label": torch.tensor([0, 1, 2])[:batch],
    }


def _cfg(modalities, fusion=None) -> dict:
    cfg = {
        "modalities": modalities,
        "vision": dict(VISION),
        "audio": {"dropout": 0.1},
        "haptic": {"dropout": 0.1},
    }
    if fusion is not None:
        cfg["fusion"] = fusion
    return cfg


CONFIGS = [
    (["vision"], None),
    (["audio"], None),
    (["haptic"], {"name": "single", "dropout": 0.2}),
    (["audio"], {"name": "learned"}),
    (ALL, None),
    (ALL, {"name": "learned", "modality_dropout": 0.3}),
    (ALL, {"name": "early", "hidden": 16, "dropout": 0.2}),
    (ALL, {"name": "late", "combine": "mean"}),
    (ALL, {"name": "late", "combine": "product"}),
    (ALL, {"name": "late", "combine": "learned"}),
    (ALL, {"name": "gated", "width": 16}),
    (["haptic", "vision"], {"name": "learned"}),
]


@pytest.mark.parametrize(("modalities", "fusion"), CONFIGS)
def test_built_model_runs_forward_and_backward(modalities, fusion):
    torch.manual_seed(0)
    model = build_classifier(SPEC, _cfg(modalities, fusion)).train()
    assert model.modalities == modalities
    batch = _batch()
    logits = model(batch)
    assert logits.shape == (3, 3)
    F.cross_entropy(logits, batch["label"]).backward()
    for name, p in model.named_parameters():
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name


def test_default_fusion_is_single_for_one_modality_and_learned_for_several():
    assert type(build_classifier(SPEC, _cfg(["audio"])).fusion).__name__ == "LinearHead"
    model = build_classifier(SPEC, _cfg(ALL))
    assert isinstance(model.fusion, LearnedFusion)
    assert model.fusion.in_features == {"vision": 16, "audio": 256, "haptic": 1024}
    assert model.fusion.fuse.in_features == 3 * 3


def test_encoders_are_sized_from_the_spec():
    model = build_classifier(SPEC, _cfg(ALL))
    vision = model.encoders["vision"]
    assert isinstance(vision, VisionTTGRU)
    assert vision.frame_shape == (3, HEIGHT, WIDTH)
    assert vision.gru.input_map.in_factors == factorize(3 * HEIGHT * WIDTH, 4)
    torch.testing.assert_close(vision.mean, torch.tensor([0.4, 0.5, 0.6]))
    torch.testing.assert_close(vision.std, torch.tensor([0.2, 0.25, 0.3]))
    assert isinstance(model.encoders["audio"], AudioCNN)
    assert model.encoders["audio"].input_shape == (2, 60, 5 * FRAMES)
    assert model.encoders["haptic"].input_shape == (7, 5 * FRAMES)


def test_explicit_in_factors_and_the_other_normalizer_layout():
    spec = copy.deepcopy(SPEC)
    spec["normalizer"] = {"mean": {"vision": [0.1, 0.2, 0.3]}, "std": {"vision": [0.5, 0.5, 0.5]}}
    cfg = _cfg(["vision"])
    cfg["vision"]["in_factors"] = [2, 3, 4, 6]
    vision = build_classifier(spec, cfg).encoders["vision"]
    assert vision.gru.input_map.in_factors == [2, 3, 4, 6]
    torch.testing.assert_close(vision.mean, torch.tensor([0.1, 0.2, 0.3]))


def test_a_model_trained_on_three_is_evaluated_with_one_removed():
    torch.manual_seed(0)
    model = build_classifier(SPEC, _cfg(ALL, {"name": "learned"})).eval()
    batch = _batch()
    with torch.no_grad():
        without_audio = model(batch, modalities=["vision", "haptic"])
        assert without_audio.shape == (3, 3)
        dropped_key = model({m: x for m, x in batch.items() if m != "audio"})
        torch.testing.assert_close(dropped_key, without_audio)
        masked = model(batch, present={"audio": False})
        torch.testing.assert_close(masked, without_audio)
        assert not torch.allclose(model(batch), without_audio)
        assert model.encode(batch, ["audio"])["audio"].shape == (3, 256)


def test_look_like_short_recordings_build():
    spec = copy.deepcopy(SPEC)
    spec["modalities"] = {"vision": {"shape": [2, 3, HEIGHT, WIDTH], "dtype": "uint8", "rate_hz": 10.0}}
    model = build_classifier(spec, _cfg(["vision"]))
    batch = {"vision": torch.zeros(2, 2, 3, HEIGHT, WIDTH, dtype=torch.uint8)}
    assert model(batch).shape == (2, 3)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda cfg, spec: cfg.update(visoin={}), r"model: unknown key\(s\) \['visoin'\]"),
        (lambda cfg, spec: cfg["audio"].update(drop=0.1), r"model.audio: unknown option\(s\) \['drop'\]"),
        (
            lambda cfg, spec: cfg["vision"].update(mean=[0.5] * 3),
            r"model.vision: unknown option\(s\) \['mean'\]",
        ),
        (lambda cfg, spec: cfg.update(fusion={"name": "sum"}), "unknown fusion 'sum'"),
        (lambda cfg, spec: cfg.update(fusion={"name": "late", "hidden": 3}), r"model.fusion \(late\)"),
        (lambda cfg, spec: cfg.update(modalities=["vision", "smell"]), "no encoder for 'smell'"),
        (lambda cfg, spec: spec["modalities"].pop("haptic"), "'haptic' is not in the data"),
        (lambda cfg, spec: spec.update(classes=[]), "at least one class"),
        (lambda cfg, spec: spec["normalizer"].pop("vision"), "no vision mean and std"),
        (lambda cfg, spec: spec["modalities"]["vision"].update(dtype="float32"), "must be 'uint8'"),
        (lambda cfg, spec: spec["modalities"]["audio"].update(shape=[60, 15]), r"\[2, F, Ta\]"),
        (lambda cfg, spec: cfg["vision"].update(in_factors=[2, 2, 2, 2]), "multiply to 16"),
    ],
)
def test_bad_configs_raise_value_error_naming_the_key(change, message):
    cfg, spec = _cfg(ALL), copy.deepcopy(SPEC)
    change(cfg, spec)
    with pytest.raises(ValueError, match=message):
        build_classifier(spec, cfg)


def test_classifier_checks_encoder_and_fusion_widths():
    with pytest.raises(ValueError, match="the fusion expects"):
        MultimodalClassifier({"audio": AudioCNN((2, 60, 10))}, LearnedFusion({"audio": 128}, 3))
    model = build_classifier(SPEC, _cfg(["audio"]))
    with pytest.raises(ValueError, match="no encoder for modalities"):
        model(_batch(), modalities=["haptic"])
    with pytest.raises(ValueError, match="none of the modalities"):
        model({"haptic": _batch()["haptic"]})


@pytest.mark.slow
def test_papers_shapes_build_and_train_one_step():
    spec = copy.deepcopy(SPEC)
    spec["classes"] = [f"c{i}" for i in range(20)]
    spec["modalities"] = {
        "vision": {"shape": [20, 3, 90, 120], "dtype": "uint8", "rate_hz": 10.0},
        "audio": {"shape": [2, 60, 100], "dtype": "float32", "rate_hz": 50.0},
        "haptic": {"shape": [7, 100], "dtype": "float32", "rate_hz": 50.0},
    }
    cfg = _cfg(ALL, {"name": "learned"})
    cfg["vision"] = {"in_factors": [2, 90, 90, 2], "hidden_factors": [6, 6, 6, 6], "ranks": [1, 4, 4, 4, 1]}
    model = build_classifier(spec, cfg)
    assert model.fusion.fuse.in_features == 60
    g = torch.Generator().manual_seed(0)
    batch = {
        "vision": torch.randint(0, 256, (5, 20, 3, 90, 120), dtype=torch.uint8, generator=g),
        "audio": torch.randn(5, 2, 60, 100, generator=g),
        "haptic": torch.randn(5, 7, 100, generator=g),
    }
    labels = torch.arange(5)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
    losses = []
    for _ in range(3):
        optimizer.zero_grad()
        loss = F.cross_entropy(model(batch), labels)
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < losses[0]
