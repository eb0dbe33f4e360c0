"""Fusions: shapes, masking of missing modalities, modality dropout, the paper's layer sizes, combinations."""

from __future__ import annotations

import math

import pytest
import torch
from torch.nn import functional as F

from mmnet.models.fusion import FUSIONS, GatedFusion, LateFusion, LearnedFusion, LinearHead

WIDTHS = {"vision": 12, "audio": 8, "haptic": 10}
N_CLASSES = 5
MULTI = [
    ("early", {}),
    ("early", {"hidden": None}),
    ("late", {"combine": "mean"}),
    ("late", {"combine": "product"}),
    ("late", {"combine": "learned"}),
    ("learned", {}),
    ("gated", {}),
]


def _features(batch: int = 6, seed: int = 0, dtype=torch.float64) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {m: torch.randn(batch, d, generator=g, dtype=dtype) for m, d in WIDTHS.items()}


def _fusion(name: str, options: dict, widths=WIDTHS, n_classes=N_CLASSES):
    torch.manual_seed(0)
    fusion = FUSIONS[name](widths, n_classes, **options).double()
    if isinstance(fusion, LateFusion) and fusion.weight_logits is not None:
        with torch.no_grad():
            fusion.weight_logits.copy_(torch.linspace(0.5, -0.3, len(widths)))  # not uniform
    return fusion.eval()


def test_registry_names():
    assert set(FUSIONS) == {"early", "late", "learned", "gated", "single"}


@pytest.mark.parametrize(("name", "options"), MULTI)
def test_output_is_logits_per_class(name, options):
    fusion = _fusion(name, options)
    logits = fusion(_features())
    assert logits.shape == (6, N_CLASSES)
    assert torch.isfinite(logits).all()


@pytest.mark.parametrize(("name", "options"), MULTI)
@pytest.mark.parametrize("removed", ["vision", "audio", "haptic"])
def test_a_missing_modality_does_not_reach_the_output(name, options, removed):
    fusion = _fusion(name, options)
    features = _features()
    with torch.no_grad():
        flagged = fusion(features, present={removed: False})
        other = dict(features, **{removed: torch.full_like(features[removed], math.nan)})
        torch.testing.assert_close(fusion(other, present={removed: False}), flagged, rtol=0, atol=0)
        absent = {m: f for m, f in features.items() if m != removed}
        torch.testing.assert_close(fusion(absent), flagged, rtol=0, atol=1e-12)
        assert not torch.allclose(fusion(features), flagged)


@pytest.mark.parametrize(("name", "options"), MULTI)
def test_per_example_presence(name, options):
    fusion = _fusion(name, options)
    features = _features(batch=4)
    mask = torch.tensor([True, False, True, False])
    with torch.no_grad():
        mixed = fusion(features, present={"audio": mask})
        full = fusion(features)
        without = fusion(features, present={"audio": False})
    torch.testing.assert_close(mixed[mask], full[mask])
    torch.testing.assert_close(mixed[~mask], without[~mask])


@pytest.mark.parametrize(("name", "options"), MULTI)
def test_modality_dropout_acts_in_training_only(name, options):
    fusion = _fusion(name, {**options, "modality_dropout": 0.5})
    plain = _fusion(name, options)
    features = _features(batch=32)
    with torch.no_grad():
        torch.testing.assert_close(fusion(features), plain(features), rtol=0, atol=0)
        fusion.train()
        torch.manual_seed(1)
        trained = fusion(features)
    assert torch.isfinite(trained).all()
    assert not torch.allclose(trained, plain(features))


def test_modality_dropout_rate_and_never_all():
    fusion = _fusion("learned", {"modality_dropout": 0.3}).train()
    torch.manual_seed(0)
    mask = fusion.presence(_features(batch=20000))
    assert mask.any(dim=1).all()
    # each modality dropped with p = 0.3; rows that lost all three (p^3) get one back
    expected_kept = 0.7 + 0.3**3 / 3
    assert mask.double().mean().item() == pytest.approx(expected_kept, abs=0.01)
    with_one_missing = fusion.presence(_features(batch=20000), present={"audio": False})
    assert not with_one_missing[:, 1].any()
    assert with_one_missing.any(dim=1).all()


@pytest.mark.parametrize(("name", "options"), [*MULTI, ("single", {})])
def test_dropout_acts_in_training_only(name, options):
    widths = {"audio": 8} if name == "single" else WIDTHS
    fusion = _fusion(name, {**options, "dropout": 0.5}, widths=widths)
    features = {m: f for m, f in _features(batch=8).items() if m in widths}
    with torch.no_grad():
        torch.testing.assert_close(fusion(features), fusion(features), rtol=0, atol=0)
        fusion.train()
        assert not torch.allclose(fusion(features), fusion(features))


def test_learned_fusion_has_the_papers_layer_sizes():
    fusion = LearnedFusion({"vision": 1296, "audio": 256, "haptic": 1024}, 20)
    assert [(h.in_features, h.out_features) for h in fusion.heads.values()] == [
        (1296, 20),
        (256, 20),
        (1024, 20),
    ]
    assert (fusion.fuse.in_features, fusion.fuse.out_features) == (60, 20)
    n_params = sum(p.numel() for p in fusion.parameters())
    assert n_params == (1296 + 256 + 1024) * 20 + 3 * 20 + 60 * 20 + 20


@pytest.mark.parametrize("depth", [1, 2, 3])
def test_a_deeper_fusion_is_an_mlp_of_that_many_hidden_layers(depth):
    fusion = LearnedFusion({"vision": 16, "audio": 8, "haptic": 4}, 20, depth=depth, width=32)
    linears = [m for m in fusion.fuse if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(60, 32)] + [(32, 32)] * (depth - 1) + [
        (32, 20)
    ]
    assert sum(isinstance(m, torch.nn.ReLU) for m in fusion.fuse) == depth
    features = {"vision": torch.randn(3, 16), "audio": torch.randn(3, 8), "haptic": torch.randn(3, 4)}
    assert fusion(features).shape == (3, 20)
    with pytest.raises(ValueError, match="depth must be >= 0"):
        LearnedFusion({"vision": 16}, 20, depth=-1)


def test_learned_fusion_is_relu_concat_relu_linear():
    fusion = _fusion("learned", {})
    features = _features()
    scores = fusion.per_modality_logits(features)
    expected = fusion.fuse(F.relu(torch.cat([F.relu(scores[m]) for m in WIDTHS], dim=1)))
    torch.testing.assert_close(fusion(features), expected)
    without = fusion.fuse(
        torch.cat([F.relu(scores["vision"]), torch.zeros(6, 5), F.relu(scores["haptic"])], dim=1)
    )
    torch.testing.assert_close(fusion(features, present={"audio": False}), without)


def test_late_product_is_the_sum_of_log_softmaxes():
    fusion = _fusion("late", {"combine": "product"})
    features = _features()
    scores = fusion.per_modality_logits(features)
    expected = sum(F.log_softmax(s, dim=-1) for s in scores.values())
    torch.testing.assert_close(fusion(features), expected)


def test_late_mean_is_the_log_of_the_mean_probability():
    fusion = _fusion("late", {"combine": "mean"})
    features = _features()
    probs = {m: F.softmax(s, dim=-1) for m, s in fusion.per_modality_logits(features).items()}
    torch.testing.assert_close(fusion(features), torch.log(sum(probs.values()) / 3))
    two = torch.log((probs["vision"] + probs["haptic"]) / 2)
    torch.testing.assert_close(fusion(features, present={"audio": False}), two)


def test_late_learned_weights_are_a_softmax_over_present_modalities():
    fusion = _fusion("late", {"combine": "learned"})
    features = _features()
    probs = {m: F.softmax(s, dim=-1) for m, s in fusion.per_modality_logits(features).items()}
    w = F.softmax(fusion.weight_logits, dim=0)
    expected = torch.log(w[0] * probs["vision"] + w[1] * probs["audio"] + w[2] * probs["haptic"])
    torch.testing.assert_close(fusion(features), expected)
    w2 = F.softmax(fusion.weight_logits[[0, 2]], dim=0)
    expected2 = torch.log(w2[0] * probs["vision"] + w2[1] * probs["haptic"])
    torch.testing.assert_close(fusion(features, present={"audio": False}), expected2)
    # logits are log-probabilities: they already sum to one
    torch.testing.assert_close(fusion(features).exp().sum(dim=1), torch.ones(6, dtype=torch.float64))


def test_gated_weights_sum_to_one_over_present_modalities():
    fusion = _fusion("gated", {"width": 7})
    features = _features()
    mask = fusion.presence(features, {"haptic": False})
    _, weights = fusion.gate_weights(features, mask)
    torch.testing.assert_close(weights.sum(dim=1), torch.ones(6, dtype=torch.float64))
    assert (weights[:, 2] == 0).all()
    assert isinstance(fusion, GatedFusion)


def test_single_head_is_a_linear_classifier_over_one_modality():
    fusion = _fusion("single", {}, widths={"haptic": 10})
    x = _features()["haptic"]
    torch.testing.assert_close(fusion({"haptic": x}), fusion.heads["haptic"](x))
    with pytest.raises(ValueError, match="exactly one modality"):
        LinearHead(WIDTHS, 5)
    with pytest.raises(ValueError, match="at least one present modality"):
        fusion({"haptic": x}, present={"haptic": False})


@pytest.mark.parametrize(("name", "options"), MULTI)
def test_one_modality_fusions_degenerate_to_a_classifier(name, options):
    fusion = _fusion(name, options, widths={"audio": 8})
    assert fusion({"audio": _features()["audio"]}).shape == (6, N_CLASSES)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda f, x: f({"smell": torch.zeros(6, 3)}), "unknown modalities"),
        (lambda f, x: f(x, present={"smell": True}), "unknown modalities"),
        (lambda f, x: f({"audio": torch.zeros(6, 9, dtype=torch.float64)}), r"\[6, 8\]"),
        (lambda f, x: f({}), "no features"),
        (lambda f, x: f(x, present=dict.fromkeys(WIDTHS, False)), "at least one present"),
        (lambda f, x: f(x, present={"audio": torch.ones(4, dtype=torch.bool)}), r"bool \[6\]"),
    ],
)
def test_bad_inputs_raise_value_error(call, message):
    fusion = _fusion("learned", {})
    with pytest.raises(ValueError, match=message):
        call(fusion, _features())


@pytest.mark.parametrize(
    ("cls", "args", "message"),
    [
        (LearnedFusion, ({}, 5), "at least one modality"),
        (LearnedFusion, ({"audio": 0}, 5), "positive width"),
        (LearnedFusion, (WIDTHS, 0), "n_classes"),
        (LateFusion, (WIDTHS, 5, "median"), "combine must be one of"),
        (FUSIONS["early"], (WIDTHS, 5, 0), "hidden"),
        (LearnedFusion, (WIDTHS, 5, 1.0), "dropout"),
    ],
)
def test_bad_arguments_raise_value_error(cls, args, message):
    with pytest.raises(ValueError, match=message):
        cls(*args)
