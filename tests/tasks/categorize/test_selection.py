"""The test predictions come from the checkpoint that validation selected, not from the last epoch."""

from __future__ import annotations

import torch

from mmnet.data.cy101.datamodule import ExplorationDataModule
from mmnet.data.cy101.prepare import prepare_data
from mmnet.run import train
from mmnet.tasks.categorize.task import CategorizeTask
from tests.configs import compose_train
from tests.test_train_entry import _tiny_overrides


def _test_probs(checkpoint, data, cfg) -> torch.Tensor:
    task = CategorizeTask.load_from_checkpoint(checkpoint, map_location="cpu").eval()
    fold = data.folds[0]
    datamodule = ExplorationDataModule(
        data.features, fold, batch_size=cfg.data.batch_size, modalities=["haptic"]
    )
    return torch.cat([task.probabilities(batch)[:, -1] for batch in datamodule.test_dataloader()])


def test_predictions_come_from_the_best_validation_checkpoint(tiny_root, tmp_path):
    cfg = compose_train(
        [
            *_tiny_overrides(tiny_root, tmp_path / "cache"),
            "model=haptic",
            "behavior=hold",
            "cv.folds=[0]",
            "trainer.max_epochs=5",
            "optim.lr=0.001",
        ]
    )
    train(cfg, tmp_path / "run")
    fold = tmp_path / "run" / "fold0"
    best, last = fold / "checkpoints" / "best.ckpt", fold / "checkpoints" / "last.ckpt"
    steps = [torch.load(p, weights_only=False)["global_step"] for p in (best, last)]
    assert steps[0] < steps[1], "this setting must have validation peak before the last epoch"
    saved = torch.load(fold / "predictions.pt", weights_only=True)["probs"]
    data = prepare_data(cfg)
    torch.testing.assert_close(saved, _test_probs(best, data, cfg))
    assert not torch.allclose(saved, _test_probs(last, data, cfg))
