"""``cv.validation=none`` (the paper's 4 training objects per category): nothing validates, the last
epoch is kept, and the test objects are read only once training is over."""

from __future__ import annotations

import json

import pytest
import torch

from mmnet.data.cy101.datamodule import ExplorationDataModule
from mmnet.run import train
from tests.configs import compose_train
from tests.test_train_entry import _tiny_overrides


def test_no_validation_trains_on_every_non_test_object_and_keeps_the_last_epoch(
    tiny_root, tmp_path, monkeypatch
):
    order: list[str] = []
    loader = ExplorationDataModule.loader

    def recording(self, split, shuffle):
        order.append(split)
        return loader(self, split, shuffle)

    monkeypatch.setattr(ExplorationDataModule, "loader", recording)
    overrides = [
        "model=haptic",
        "behavior=hold",
        "cv.folds=[0]",
        "trainer.max_epochs=2",
        "cv.validation=none",
    ]
    cfg = compose_train([*_tiny_overrides(tiny_root, tmp_path / "cache"), *overrides])
    train(cfg, tmp_path / "run")
    assert "val" not in order and order.index("test") > max(i for i, s in enumerate(order) if s == "train")
    fold = json.loads((tmp_path / "run" / "fold0" / "metrics.json").read_text())
    assert fold["val_objects"] == [] and not set(fold["train_objects"]) & set(fold["test_objects"])
    assert len(fold["train_objects"]) == 4 * len(fold["test_objects"])  # 4 of each category's 5
    checkpoints = tmp_path / "run" / "fold0" / "checkpoints"
    steps = [
        torch.load(checkpoints / f, weights_only=False)["global_step"] for f in ("best.ckpt", "last.ckpt")
    ]
    assert steps[0] == steps[1] > 0  # the kept model is the last epoch's


def test_no_validation_refuses_early_stopping(tiny_root, tmp_path):
    overrides = [
        "model=haptic",
        "behavior=hold",  # a behavior the tiny root holds: the default (shake) would be generated into it
        "cv.folds=[0]",
        "cv.validation=none",
        "callbacks.early_stopping.enabled=true",
    ]
    cfg = compose_train([*_tiny_overrides(tiny_root, tmp_path / "cache"), *overrides])
    with pytest.raises(ValueError, match="early_stopping needs validation"):
        train(cfg, tmp_path / "run")
    assert list(tmp_path.iterdir()) == []  # refused before any data was read or cached
