"""The grounding model: shapes, box decoding and target assignment against torchvision, the loss, and a
training smoke that overfits a handful of real (generated) scenes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from torchvision.ops import box_iou

from mmnet.data.scenes.datamodule import SceneDataModule
from mmnet.data.scenes.prepare import prepare_scenes, split_scenes
from mmnet.metrics.grounding import GroundingAccuracy, box_hits
from mmnet.models.grounding import (
    STRIDE,
    GroundingModel,
    assign,
    candidate_boxes,
    coordinate_channels,
    decode,
    grounding_loss,
    top_boxes,
)
from tests.configs import compose_train, on_existing_data

ANCHORS = torch.tensor([[20.0, 20.0], [40.0, 40.0], [60.0, 30.0]])
SMALL = {"widths": (8, 16, 16, 32, 32), "blocks": (1, 1, 1, 1), "fusion": (32, 32, 16), "head": 32}


def test_forward_gives_a_score_and_box_per_anchor_and_cell():
    model = GroundingModel(20, ANCHORS, **SMALL, text_hidden=8).eval()  # batch norm: running statistics
    images = torch.randint(0, 255, (2, 3, 96, 128), dtype=torch.uint8)
    tokens = torch.tensor([[3, 4, 5, 0], [6, 7, 0, 0], [3, 3, 3, 3]])
    raw = model(images, tokens, torch.tensor([3, 2, 4]), torch.tensor([0, 1, 1]))
    assert raw.shape == (3, 3, 96 // STRIDE, 128 // STRIDE, 5)
    pad_changed = model(images, torch.tensor([[3, 4, 5, 9]]), torch.tensor([3]), torch.tensor([0]))
    assert torch.allclose(pad_changed, raw[:1], atol=1e-5)  # what lies past the length is never read


def test_coordinates_span_the_grid():
    c = coordinate_channels(3, 4)
    assert c.shape == (8, 3, 4)
    assert c[0, 0, 0] == -1 and c[2, 0, -1] == 1 and c[1, 0, 0] == -1 and c[3, -1, 0] == 1
    assert torch.allclose(c[6], torch.full((3, 4), 0.25)) and torch.allclose(c[7], torch.full((3, 4), 1 / 3))


def test_assigned_targets_decode_back_to_their_boxes():
    boxes = [
        torch.tensor([[10.0, 20.0, 34.0, 41.0]]),
        torch.tensor([[50.0, 5.0, 110.0, 40.0], [0.0, 0.0, 18.0, 17.0]]),
    ]
    rows, positions, regression = assign(boxes, ANCHORS, (6, 8))
    raw = torch.zeros(2, 3, 6, 8, 5)
    t = regression.clone()
    t[:, :2] = torch.logit(t[:, :2].clamp(1e-6, 1 - 1e-6))
    raw.view(2, -1, 5)[rows, positions, 1:] = t
    _, decoded = decode(raw, ANCHORS)
    for row, position, truth in zip(rows, positions, torch.cat(boxes), strict=True):
        assert box_iou(decoded[row, position][None], truth[None])[0, 0] > 0.999
    # the anchor chosen is the best-fitting shape: the wide box takes the 60 x 30 anchor
    assert positions[1] // (6 * 8) == 2


def test_the_loss_falls_and_candidates_keep_every_positive():
    torch.manual_seed(0)
    model = GroundingModel(20, ANCHORS, **SMALL, text_hidden=8)
    images = torch.randint(0, 255, (1, 3, 96, 128), dtype=torch.uint8)
    tokens, lengths, scene = torch.tensor([[3, 4, 5]]), torch.tensor([3]), torch.tensor([0])
    targets = [torch.tensor([[10.0, 10.0, 30.0, 30.0], [80.0, 50.0, 100.0, 70.0]])]
    optimizer = torch.optim.Adam(model.parameters(), 3e-3)
    losses = []
    for _ in range(60):
        loss = grounding_loss(model(images, tokens, lengths, scene), targets, model.anchors)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.3 * losses[0]
    model.eval()
    raw = model(images, tokens, lengths, scene)
    boxes, probs = candidate_boxes(raw, model.anchors, ratio=0.1)[0]
    assert box_hits(boxes[:2], targets[0][None].expand(2, -1, -1)).all()  # both bottles, and no other first
    assert torch.allclose(probs[:2], torch.full((2,), 0.5), atol=0.15)
    assert box_hits(top_boxes(raw, model.anchors)[0], targets[0][None]).all()


def test_accuracy_counts_a_hit_on_any_right_box():
    metric = GroundingAccuracy()
    predicted = torch.tensor([[0.0, 0.0, 10.0, 10.0], [0.0, 0.0, 10.0, 10.0]])
    right = torch.tensor([[[50.0, 50, 60, 60], [1.0, 1, 10, 10]], [[5.0, 5, 15, 15], [0.0, 0, 0, 0]]])
    metric.update(predicted, right)
    assert float(metric.compute()) == pytest.approx(0.5)  # IoU 0.81 hits; IoU 25/175 does not


def test_training_overfits_a_handful_of_scenes(scenes_root, tmp_path):
    cfg = compose_train(
        [*on_existing_data("sort", scenes_root, tmp_path), "data.features.image_size=[256,192]"]
    )
    data = prepare_scenes(cfg)
    fold = split_scenes(data, 0.15, 0.18, 0)
    fold = dataclasses.replace(fold, train=fold.train[:3])
    module = SceneDataModule(
        data,
        fold,
        per_scene=None,
        augment=False,
        batch_size=3,
    )
    module.setup()
    batch = next(iter(module.loader("train", shuffle=False)))
    torch.manual_seed(0)
    model = GroundingModel(
        len(module.spec.vocabulary), [[20.0, 20.0], [40.0, 40.0], [55.0, 55.0]], **SMALL, text_hidden=16
    )
    optimizer = torch.optim.Adam(model.parameters(), 3e-3)
    right = [r[:n] for r, n in zip(batch["right"], batch["n_right"].tolist(), strict=True)]
    for _ in range(100):  # every expression hit from step 60 on, 0.98 at 50 (2026-12-18)
        loss = grounding_loss(
            model(batch["images"], batch["tokens"], batch["lengths"], batch["scene"]), right, model.anchors
        )
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    model.eval()
    with torch.no_grad():
        boxes, _ = top_boxes(
            model(batch["images"], batch["tokens"], batch["lengths"], batch["scene"]), model.anchors
        )
    accuracy = float(box_hits(boxes, batch["right"]).float().mean())
    assert len(boxes) >= 30 and accuracy >= 0.9, f"{accuracy:.2f} of {len(boxes)} training expressions"
    assert np.isfinite(float(loss))
