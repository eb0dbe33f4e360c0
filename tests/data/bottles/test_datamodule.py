"""The bottle datamodule on tiny synthetic clips: batches of both models, labels, standardisation, spec."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from mmnet.data.bottles.datamodule import BottleDataModule, target_classes
from mmnet.data.bottles.features import VGGISH_PATCH_FRAMES
from mmnet.data.bottles.prepare import PreparedBottles, prepare_bottles
from mmnet.data.bottles.protocol import content_fill_label, content_label
from mmnet.data.splits import split_per_class


@pytest.fixture(scope="module")
def data(bottles_runs_root, tmp_path_factory) -> PreparedBottles:
    cfg = OmegaConf.create(
        {
            "data": {
                "layout": "bottles",
                "generate": None,
                "root": str(bottles_runs_root),
                "on_bad": "error",
                "features": {"noise_threshold_db": None},
            },
            "cache_dir": str(tmp_path_factory.mktemp("bottles_cache")),
            "progress": False,
        }
    )
    return prepare_bottles(cfg)


@pytest.fixture(scope="module")
def rows(data) -> dict[str, np.ndarray]:
    """5:1 train/test by trial within each content, then 4:1 of the training trials for validation."""
    labels, trials = [b[0] for b in data.table.bottles], data.table.trials
    train_all, test = split_per_class(labels, trials, (5, 1), 0)
    train, val = split_per_class([labels[i] for i in train_all], [trials[i] for i in train_all], (4, 1), 1)
    return {"train": train_all[train], "val": train_all[val], "test": test}


def _dm(data, rows, kind="bigru", action="shake", target="content", **kw) -> BottleDataModule:
    features = {"bigru": "mfcc", "vggish": "log_mel"}.get(kind, kind)
    return BottleDataModule(data, rows, action, target, features, **{"batch_size": 5, **kw})


def test_bigru_batches_are_standardised_mfcc_segments_with_lengths_and_zero_padding(data, rows):
    dm = _dm(data, rows)
    batch = next(iter(dm.loader("test", shuffle=False)))  # the 5 segments of the first test clip
    assert set(batch) == {"x", "lengths", "label", "bottle"}
    assert batch["x"].dtype == torch.float32 and batch["x"].shape[::2] == (5, 21)
    assert batch["lengths"].dtype == torch.int64 and batch["label"].dtype == torch.int64
    clip = next(i for i in rows["test"] if data.table.action[i] == "shake")
    mfcc = data.mfcc[clip]
    bounds = [i * len(mfcc) // 5 for i in range(6)]
    assert batch["lengths"].tolist() == np.diff(bounds).tolist()
    assert batch["x"].shape[1] == max(np.diff(bounds)) and len(set(batch["lengths"].tolist())) == 2
    expected = (mfcc - dm.scaler.mean) / dm.scaler.std
    for b, (start, end) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        np.testing.assert_allclose(batch["x"][b, : end - start].numpy(), expected[start:end], atol=1e-4)
        assert (batch["x"][b, end - start :] == 0).all()
    assert batch["bottle"] == [data.table.bottles[clip]] * 5


def test_all_actions_bigru_examples_concatenate_one_segment_of_each_action(data, rows):
    batch = next(iter(_dm(data, rows, action="all").train_dataloader()))
    n = len(data.mfcc[0])
    assert all(4 * (n // 5) <= length <= 4 * (n // 5 + 1) for length in batch["lengths"].tolist())
    assert batch["x"].shape[1] == int(batch["lengths"].max())


@pytest.mark.parametrize(("action", "patches"), [("shake", 1), ("all", 4)])
def test_vggish_batches_are_middle_log_mel_patches_of_each_segment(data, rows, action, patches):
    dm = _dm(data, rows, kind="vggish", action=action)
    batch = next(iter(dm.loader("test", shuffle=False)))
    assert batch["x"].dtype == torch.float32 and batch["x"].shape == (5, patches, 96, 64)
    assert batch["lengths"].tolist() == [patches] * 5
    if action == "shake":
        clip = next(i for i in rows["test"] if data.table.action[i] == "shake")
        frames = data.log_mel[clip][: len(data.log_mel[clip]) // 5]  # its first segment
        start = (len(frames) - VGGISH_PATCH_FRAMES) // 2
        expected = (frames[start : start + VGGISH_PATCH_FRAMES] - dm.scaler.mean) / dm.scaler.std
        np.testing.assert_allclose(batch["x"][0, 0].numpy(), expected, atol=1e-4)


@pytest.mark.parametrize(
    ("target", "n_classes", "label_of"),
    [("content", 12, content_label), ("content_fill", 34, content_fill_label)],
)
def test_labels_index_the_targets_classes(data, rows, target, n_classes, label_of):
    dm = _dm(data, rows, action="all", target=target, batch_size=64)
    assert len(dm.classes) == n_classes
    seen = 0
    for split in ("train", "val", "test"):
        for batch in dm.loader(split, shuffle=False):
            labels = batch["label"].tolist()
            assert all(0 <= label < n_classes for label in labels)
            assert [dm.classes[label] for label in labels] == [label_of(b) for b in batch["bottle"]]
            seen += len(labels)
    assert seen > 0


@pytest.mark.parametrize("kind", ["bigru", "vggish"])
def test_standardisation_uses_the_training_clips_only(data, rows, kind):
    dm = _dm(data, rows, kind=kind)
    frames = np.concatenate([dm.scaler(dm.frames[i]) for i in rows["train"]]).astype(np.float64)
    np.testing.assert_allclose(frames.mean(0), 0.0, atol=1e-3)
    np.testing.assert_allclose(frames.std(0), 1.0, atol=1e-3)
    moved = set(rows["test"].tolist()) | set(rows["val"].tolist())
    field = "mfcc" if kind == "bigru" else "log_mel"
    changed = replace(
        data, **{field: [f + 50.0 if i in moved else f for i, f in enumerate(getattr(data, field))]}
    )
    other = _dm(changed, rows, kind=kind)
    np.testing.assert_array_equal(other.scaler.mean, dm.scaler.mean)
    np.testing.assert_array_equal(other.scaler.std, dm.scaler.std)
    test_x = next(iter(other.test_dataloader()))["x"]
    assert test_x.mean() > 1.0  # the test clips are scaled with the training statistics, not their own


@pytest.mark.parametrize(
    ("kind", "target", "shape", "rate"),
    [("bigru", "content", (None, 21), 1 / 0.015), ("vggish", "content_fill", (None, 96, 64), None)],
)
def test_spec_is_a_recording_classification_of_the_targets_classes(data, rows, kind, target, shape, rate):
    spec = _dm(data, rows, kind=kind, target=target).spec
    assert (spec.problem, spec.resolution) == ("classification", "recording")
    assert spec.classes == tuple(str(c) for c in target_classes(target))
    assert list(spec.modalities) == ["audio"] and spec.modalities["audio"].shape == shape
    assert spec.modalities["audio"].rate_hz == (pytest.approx(rate) if rate else None)


def _first_batch(data, rows, seed: int) -> torch.Tensor:
    return next(iter(_dm(data, rows, seed=seed).train_dataloader()))["x"]


def test_the_seed_fixes_the_training_order(data, rows):
    first = _first_batch(data, rows, 0)
    assert torch.equal(first, _first_batch(data, rows, 0))
    assert not torch.equal(first, _first_batch(data, rows, 1))


def test_unknown_features_or_target_raises(data, rows):
    with pytest.raises(ValueError, match="features='lstm'"):
        _dm(data, rows, kind="lstm")
    with pytest.raises(ValueError, match="target"):
        _dm(data, rows, target="fill")
