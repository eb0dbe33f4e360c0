"""The cereal datamodule on small in-memory recordings: batches, pooling, standardisation, spec, order."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from mmnet.data.cereal.datamodule import CerealDataModule, pool_frames, unpool_labels
from mmnet.data.cereal.features import RecordingFeatures
from mmnet.data.cereal.layout import CLASSES
from mmnet.data.cereal.views import ViewSpec
from mmnet.data.splits import Fold

PAIRS = (("cereal_1", "cup_1"), ("cereal_1", "milk_1"), ("cup_1", "milk_1"))
LENGTHS = (50, 37, 64, 23, 41, 29, 45, 33, 30, 26)
"""Training rows 0-7, validation row 8, test row 9."""
FOLD = Fold(
    index=0,
    train=np.arange(8),
    val=np.array([8]),
    test=np.array([9]),
    train_groups=("s01", "s02"),
    val_groups=("s03",),
    test_groups=("s04",),
)
SPEC = ViewSpec(("audio", "pose"), audio_coefficients=5, pose="d", pair_specific=False)


def _recording(i: int, n: int, rng: np.random.Generator) -> RecordingFeatures:
    subject = "s01" if i < 4 else "s02" if i < 8 else "s03" if i == 8 else "s04"
    return RecordingFeatures(
        id=f"{subject}/r{i:02d}",
        subject=subject,
        times_s=np.arange(n) / 120.0,
        audio=(rng.normal(size=(n, 39)) * rng.uniform(0.5, 3.0, 39) + rng.uniform(-5, 5, 39)).astype(
            np.float32
        ),
        pose=(rng.normal(size=(n, len(PAIRS), 3)) * 0.2 + 0.5).astype(np.float32),
        pairs=PAIRS,
        labels=rng.integers(0, len(CLASSES), n).astype(np.int64),
    )


@pytest.fixture(scope="module")
def recordings() -> list[RecordingFeatures]:
    rng = np.random.default_rng(0)
    return [_recording(i, n, rng) for i, n in enumerate(LENGTHS)]


def _datamodule(recordings, **kw) -> CerealDataModule:
    kw = {"spec": SPEC, "classes": CLASSES, "frame_stride": 1, "batch_size": 4, **kw}
    return CerealDataModule(recordings, FOLD, **kw)


def _standardised(dm: CerealDataModule, r: RecordingFeatures) -> np.ndarray:
    """The expected stride-1 features of ``r``: a[1..5] then d of each pair, with the training statistics."""
    audio = (r.audio[:, :5] - dm.scaler.audio.mean[:5]) / dm.scaler.audio.std[:5]
    pose = (r.pose[:, :, 0] - dm.scaler.pose.mean[0]) / dm.scaler.pose.std[0]
    return np.concatenate([audio, pose], axis=1)


def test_batches_zero_pad_features_and_minus_one_pad_labels(recordings):
    dm = _datamodule(recordings)
    batch = next(iter(dm.loader("train", shuffle=False)))
    assert set(batch) == {"features", "labels", "lengths", "id"}
    assert batch["id"] == [r.id for r in recordings[:4]]
    assert batch["features"].dtype == torch.float32 and batch["features"].shape == (4, 64, 5 + len(PAIRS))
    assert batch["labels"].dtype == torch.int64 and batch["labels"].shape == (4, 64)
    assert batch["lengths"].dtype == torch.int64 and batch["lengths"].tolist() == list(LENGTHS[:4])
    for b, r in enumerate(recordings[:4]):
        n = len(r)
        np.testing.assert_array_equal(batch["labels"][b, :n].numpy(), r.labels)
        assert (batch["labels"][b, n:] == -1).all()
        assert (batch["features"][b, n:] == 0).all()
        np.testing.assert_allclose(batch["features"][b, :n].numpy(), _standardised(dm, r), atol=1e-5)


def test_val_and_test_loaders_hold_their_fold_rows_in_order(recordings):
    dm = _datamodule(recordings, batch_size=8)
    train_ids = [i for batch in dm.train_dataloader() for i in batch["id"]]
    assert sorted(train_ids) == sorted(r.id for r in recordings[:8])
    assert [i for batch in dm.val_dataloader() for i in batch["id"]] == [recordings[8].id]
    assert [i for batch in dm.test_dataloader() for i in batch["id"]] == [recordings[9].id]


def test_frame_stride_averages_blocks_and_labels_them_by_their_middle_frame(recordings):
    stride = 4
    pooled = next(iter(_datamodule(recordings, frame_stride=stride).loader("train", shuffle=False)))
    plain = _datamodule(recordings)
    for b, r in enumerate(recordings[:4]):
        n, blocks = len(r), -(-len(r) // stride)
        assert int(pooled["lengths"][b]) == blocks
        starts = np.arange(blocks) * stride
        middles = starts + np.minimum(stride, n - starts) // 2
        np.testing.assert_array_equal(pooled["labels"][b, :blocks].numpy(), r.labels[middles])
        assert (pooled["labels"][b, blocks:] == -1).all()
        full = n // stride  # whole blocks: the plain mean of their frames
        x = _standardised(plain, r)[: full * stride].reshape(full, stride, -1).mean(axis=1)
        np.testing.assert_allclose(pooled["features"][b, :full].numpy(), x, atol=1e-5)


def test_pool_then_unpool_labels_restores_the_frame_count_and_block_labels():
    labels = np.repeat(np.array([3, 0, 6, 1, 5]), [8, 4, 12, 4, 3])  # runs of whole 4-frame blocks, then 3
    x = np.arange(len(labels), dtype=np.float32)[:, None]
    pooled_x, pooled = pool_frames(x, labels, 4)
    assert pooled_x.shape == (8, 1) and pooled_x.dtype == np.float32
    np.testing.assert_allclose(pooled_x[:7, 0], np.arange(7) * 4 + 1.5)
    np.testing.assert_array_equal(pooled, [3, 3, 0, 6, 6, 6, 1, 5])
    restored = unpool_labels(pooled, 4, len(labels))
    assert len(restored) == len(labels)
    np.testing.assert_array_equal(restored, labels)
    same_x, same = pool_frames(x, labels, 1)
    np.testing.assert_array_equal(same, labels)
    np.testing.assert_array_equal(unpool_labels(same, 1, len(labels)), labels)


def test_standardisation_is_fitted_on_training_recordings_only(recordings):
    dm = _datamodule(recordings)
    shifted = [
        r if i < 8 else replace(r, audio=r.audio + 1000.0, pose=r.pose + 1000.0)
        for i, r in enumerate(recordings)
    ]
    other = _datamodule(shifted)
    for a, b in ((dm.scaler.audio, other.scaler.audio), (dm.scaler.pose, other.scaler.pose)):
        np.testing.assert_array_equal(a.mean, b.mean)
        np.testing.assert_array_equal(a.std, b.std)
    frames = []
    for batch in dm.loader("train", shuffle=False):
        frames += [f[:n].numpy() for f, n in zip(batch["features"], batch["lengths"], strict=True)]
    x = np.concatenate(frames).astype(np.float64)
    np.testing.assert_allclose(x[:, :5].mean(0), 0.0, atol=1e-5)
    np.testing.assert_allclose(x[:, :5].std(0), 1.0, atol=1e-4)
    pose = x[:, 5:].ravel()  # d is standardised over every pair's frames together
    assert abs(pose.mean()) < 1e-5 and abs(pose.std() - 1.0) < 1e-4
    val = next(iter(other.val_dataloader()))["features"]
    assert val[0, :, :5].mean() > 100  # validation frames use the training statistics, unrefitted


@pytest.mark.parametrize(
    ("modalities", "pose", "columns"),
    [
        (("audio", "pose"), "d+theta", {"audio": (0, 5), "pose": (5, 11)}),
        (("audio",), "d", {"audio": (0, 5)}),
        (("pose",), "d+theta+d_theta", {"pose": (0, 9)}),
    ],
)
def test_spec_describes_the_batches(recordings, modalities, pose, columns):
    classes = tuple(f"c{i}" for i in range(len(CLASSES)))
    spec = ViewSpec(modalities, audio_coefficients=5, pose=pose, pair_specific=False)
    dm = _datamodule(recordings, spec=spec, classes=classes, frame_stride=8)
    s = dm.spec
    assert (s.problem, s.resolution, s.classes) == ("segmentation", "frame", classes)
    assert s.frame_rate_hz == pytest.approx(15.0)
    assert list(s.modalities) == list(columns)
    for name, (a, b) in columns.items():
        m = s.modalities[name]
        assert m.columns == (a, b) and m.shape == (None, b - a) and m.rate_hz == pytest.approx(15.0)
    batch = next(iter(dm.loader("train", shuffle=False)))
    assert s.in_features == batch["features"].shape[-1]


def _train_order(recordings, seed: int) -> list[str]:
    dm = _datamodule(recordings, batch_size=1, seed=seed)
    return [batch["id"][0] for batch in dm.train_dataloader()]


def test_the_seed_fixes_the_training_order(recordings):
    first = _train_order(recordings, 0)
    assert first == _train_order(recordings, 0)
    assert sorted(first) == sorted(r.id for r in recordings[:8])
    assert _train_order(recordings, 1) != first


def test_invalid_settings_raise(recordings):
    with pytest.raises(ValueError, match="frame_stride"):
        _datamodule(recordings, frame_stride=0)
    with pytest.raises(ValueError, match="pair_specific"):
        _datamodule(recordings, spec=replace(SPEC, pair_specific=True))
    with pytest.raises(ValueError, match="'dev'"):
        _datamodule(recordings).loader("dev", shuffle=False)
