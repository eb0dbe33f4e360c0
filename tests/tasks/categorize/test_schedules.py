"""Training schedules: the staged network takes the modality networks' weights and trains only its
fusion layer; the late one combines them untrained."""

from __future__ import annotations

import pytest
import torch

from mmnet.run import train
from mmnet.tasks.categorize.schedules import fusion_model, modality_model, take_modality_networks
from mmnet.tasks.categorize.task import CategorizeTask
from tests.configs import compose_train
from tests.models.test_classifier import ALL, SPEC, _batch, _cfg
from tests.test_train_entry import SMALL_MODEL, _tiny_overrides


def _networks() -> dict[str, CategorizeTask]:
    torch.manual_seed(1)
    return {m: CategorizeTask(SPEC, modality_model(_cfg(ALL), m), lr=1e-2) for m in ALL}


def test_the_staged_schedule_trains_the_fusion_layer_alone():
    networks = _networks()
    task = CategorizeTask(SPEC, fusion_model(_cfg(ALL), "staged"), lr=1e-2, frozen=True)
    take_modality_networks(task, networks)
    frozen = {k: v.clone() for k, v in task.state_dict().items() if not k.startswith("model.fusion.fuse")}
    fuse = {k: v.clone() for k, v in task.model.fusion.fuse.state_dict().items()}
    optimizer = task.configure_optimizers()
    task.train()
    assert all(not m.training for m in task.modality_networks())  # batch norm and dropout stay fixed
    for _ in range(3):
        loss, *_ = task.evaluate(_batch(), "train")
        optimizer.zero_grad()
        loss.backward()
        assert all(p.grad is None for m in task.modality_networks() for p in m.parameters())
        optimizer.step()
    after = task.state_dict()
    assert all(torch.equal(after[k], v) for k, v in frozen.items())  # running statistics included
    assert any(not torch.equal(task.model.fusion.fuse.state_dict()[k], v) for k, v in fuse.items())
    for m, network in networks.items():  # the modality networks are what was copied
        weights = network.model.encoders[m].state_dict()
        assert all(torch.equal(task.model.encoders[m].state_dict()[k], v) for k, v in weights.items())


def test_the_late_schedule_averages_the_modality_networks_probabilities():
    networks = _networks()
    task = CategorizeTask(SPEC, fusion_model(_cfg(ALL), "late"), lr=1e-2)
    take_modality_networks(task, networks)
    task.eval()
    batch = _batch()
    with torch.no_grad():
        expected = torch.stack([n.eval()(batch).softmax(-1) for n in networks.values()]).mean(0)
        torch.testing.assert_close(task(batch).exp(), expected)


@pytest.mark.parametrize("schedule", ["staged", "late"])
def test_a_schedule_trains_the_modality_networks_in_their_folders(tiny_root, tmp_path, schedule):
    overrides = ["behavior=hold", "cv.folds=[0]", "trainer.max_epochs=1", f"model.schedule={schedule}"]
    cfg = compose_train([*_tiny_overrides(tiny_root, tmp_path / "cache"), *SMALL_MODEL, *overrides])
    results = train(cfg, tmp_path / "run")
    assert 0.0 <= results["accuracy"]["mean"] <= 1.0
    fold = tmp_path / "run" / "fold0"
    for m in ("vision", "audio", "haptic"):
        assert (fold / f"modality_{m}" / "checkpoints" / "best.ckpt").is_file()
    assert (fold / "checkpoints" / "best.ckpt").is_file() == (schedule == "staged")
    assert (fold / "predictions.pt").is_file()


def test_staged_needs_a_fusion_with_heads_per_modality():
    with pytest.raises(ValueError, match="model.schedule=staged .* not model.fusion=gated"):
        fusion_model({"fusion": {"name": "gated"}}, "staged")
