"""Every family's fold leaves a TensorBoard a user can read: per-epoch losses and learning rate where it
trains with Lightning, and the fold's test and validation metrics with the run's hyper-parameters."""

from __future__ import annotations

import contextlib
from pathlib import Path

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from mmnet.run import train
from tests.configs import compose_train, on_existing_data
from tests.test_train_entry import _tiny_overrides


def _tags(tb: Path) -> set[str]:
    tags: set[str] = set()
    for events in tb.rglob("events.out.tfevents.*"):
        accumulator = EventAccumulator(str(events))
        accumulator.Reload()
        tags |= set(accumulator.Tags()["scalars"])
        with contextlib.suppress(KeyError):  # an event file without hyper-parameters
            tags |= {f"plugin:{p}" for p in accumulator.PluginTagToContent("hparams")}
    return tags


def test_a_categorization_fold_logs_epoch_losses_learning_rate_and_its_metrics(tiny_root, tmp_path):
    overrides = [*_tiny_overrides(tiny_root, tmp_path / "cache"), "model=haptic", "behavior=hold"]
    train(compose_train([*overrides, "cv.folds=[0]", "trainer.max_epochs=2"]), tmp_path / "run")
    tags = _tags(tmp_path / "run" / "fold0" / "tb")
    assert {"train_loss_epoch", "val_loss", "val_acc", "lr-Adam", "test/accuracy", "test/macro_f1"} <= tags
    assert "plugin:_hparams_/session_start_info" in tags
    assert "hp_metric" not in tags


def test_the_classical_segmentation_and_contents_folds_log_their_metrics(
    cereal_runs_root, bottles_runs_root, tmp_path
):
    segment = [*on_existing_data("segment", cereal_runs_root, tmp_path / "c1"), "cv.k=3", "cv.folds=[0]"]
    train(compose_train([*segment, "model.hmm.iterations=2"]), tmp_path / "segment")
    tags = _tags(tmp_path / "segment" / "fold0" / "tb")
    assert {"test/frame_accuracy", "test/edit", "test/f1@50", "val/frame_accuracy"} <= tags
    contents = [*on_existing_data("contents", bottles_runs_root, tmp_path / "c2"), "trainer.max_epochs=1"]
    train(compose_train([*contents, "action=yaw"]), tmp_path / "contents")
    tags = _tags(tmp_path / "contents" / "fold0" / "tb")
    assert {"test/accuracy", "train_loss_epoch", "val_acc", "lr-Adam"} <= tags
