"""FeatureDataset, fit_normalizers and ExplorationDataModule on a tiny in-memory FeatureSet."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
import torch

from mmnet.data.cy101.datamodule import ExplorationDataModule, FeatureDataset, fit_normalizers
from mmnet.data.cy101.featureset import FeatureSet
from mmnet.data.normalize import Standardizer
from mmnet.data.splits import object_folds

CATEGORIES, OBJECTS, EXECUTIONS = 20, 5, 2
T, H, W = 4, 9, 12
F, TA, J, TH = 6, 20, 7, 20
SHAPES = {"vision": [T, 3, H, W], "audio": [2, F, TA], "haptic": [J, TH]}


def make_features(held_out_offset: float = 0.0, seed: int = 0) -> FeatureSet:
    """20 categories x 5 objects x 2 executions; rows of objects 0 and 1 (test and val of fold 0) shifted."""
    rng = np.random.default_rng(seed)
    classes = [f"cat{c:02d}" for c in range(CATEGORIES)]
    rows = [(c, f"{c}_obj{o}", e) for e in (1, 2) for c in classes for o in range(OBJECTS)]
    n = len(rows)
    audio = rng.normal(-40.0, 5.0, (n, 2, F, TA)) * np.linspace(0.5, 2.0, F)[:, None]
    haptic = rng.normal(0.0, 1.0, (n, J, TH)) * np.arange(1, J + 1)[:, None] + np.arange(J)[:, None]
    vision = rng.integers(0, 200, (n, T, 3, H, W), dtype=np.uint8)
    vision[:, :, 1] //= 2
    held_out = np.array([obj.endswith(("obj0", "obj1")) for _, obj, _ in rows])
    audio[held_out] += held_out_offset
    haptic[held_out] -= held_out_offset
    if held_out_offset:
        vision[held_out] = 255
    return FeatureSet(
        arrays={"vision": vision, "audio": audio.astype(np.float32), "haptic": haptic.astype(np.float32)},
        objects=[obj for _, obj, _ in rows],
        categories=[c for c, _, _ in rows],
        executions=[e for _, _, e in rows],
        recording_ids=[f"{obj}/exec_{e}/shake" for _, obj, e in rows],
        classes=classes,
        rates_hz={"vision": 10.0, "audio": 50.0, "haptic": 50.0},
    )


@pytest.fixture(scope="module")
def features() -> FeatureSet:
    return make_features()


@pytest.fixture(scope="module")
def fold(features):
    return object_folds(features.objects, features.categories)[0]


def loader_order(features, fold, seed: int, num_workers: int = 0) -> list[int]:
    dm = ExplorationDataModule(features, fold, batch_size=7, seed=seed, num_workers=num_workers)
    dm.setup("fit")
    return [i for batch in dm.train_dataloader() for i in batch["index"].tolist()]


def test_batch_keys_dtypes_and_shapes(features, fold):
    dm = ExplorationDataModule(features, fold, batch_size=5)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert set(batch) == {"vision", "audio", "haptic", "label", "object", "execution", "index"}
    assert batch["vision"].dtype == torch.uint8
    assert batch["audio"].dtype == batch["haptic"].dtype == torch.float32
    for name, shape in SHAPES.items():
        assert list(batch[name].shape) == [5, *shape]
    assert batch["label"].dtype == torch.int64
    assert batch["label"].shape == (5,)
    rows = batch["index"].tolist()
    assert batch["label"].tolist() == features.labels[rows].tolist()
    assert batch["object"] == [features.objects[r] for r in rows]
    assert batch["execution"].tolist() == [features.executions[r] for r in rows]
    assert torch.equal(batch["vision"][0], torch.from_numpy(features.arrays["vision"][rows[0]]))
    sizes = {split: len(getattr(dm, f"{split}_dataloader")().dataset) for split in ("train", "val", "test")}
    assert sizes == {"train": 120, "val": 40, "test": 40}


def test_normalizer_matches_numpy_on_training_rows(features, fold):
    norm = fit_normalizers(features, fold.train, chunk_rows=7)
    audio = features.arrays["audio"][fold.train].astype(np.float64)
    haptic = features.arrays["haptic"][fold.train].astype(np.float64)
    pixels = features.arrays["vision"][fold.train].astype(np.float64) / 255.0
    assert norm["audio"].mean.shape == norm["audio"].std.shape == (2, F, 1)
    assert norm["haptic"].mean.shape == norm["haptic"].std.shape == (J, 1)
    assert norm["vision"].mean.shape == norm["vision"].std.shape == (3,)
    np.testing.assert_allclose(norm["audio"].mean, audio.mean(axis=(0, 3))[..., None], rtol=1e-10)
    np.testing.assert_allclose(norm["audio"].std, audio.std(axis=(0, 3))[..., None], rtol=1e-10)
    np.testing.assert_allclose(norm["haptic"].mean, haptic.mean(axis=(0, 2))[..., None], rtol=1e-10)
    np.testing.assert_allclose(norm["haptic"].std, haptic.std(axis=(0, 2))[..., None], rtol=1e-10)
    np.testing.assert_allclose(norm["vision"].mean, pixels.mean(axis=(0, 1, 3, 4)), rtol=1e-10)
    np.testing.assert_allclose(norm["vision"].std, pixels.std(axis=(0, 1, 3, 4)), rtol=1e-10)


def test_normalizer_ignores_validation_and_test_rows(features, fold):
    shifted = make_features(held_out_offset=1e4)
    assert set(fold.val_groups) | set(fold.test_groups) == {
        o for o in shifted.objects if o.endswith(("obj0", "obj1"))
    }
    clean = ExplorationDataModule(features, fold).spec.normalizer
    dirty = ExplorationDataModule(shifted, fold).spec.normalizer
    for name in ("vision", "audio", "haptic"):
        np.testing.assert_allclose(dirty[name]["mean"], clean[name]["mean"], rtol=1e-12)
        np.testing.assert_allclose(dirty[name]["std"], clean[name]["std"], rtol=1e-12)
    assert ExplorationDataModule(shifted, fold).spec.normalizer == dirty


def test_training_samples_are_standardised(features, fold):
    dataset = FeatureDataset(features, fold.train, fit_normalizers(features, fold.train))
    audio = torch.stack([dataset[i]["audio"] for i in range(len(dataset))]).double()
    haptic = torch.stack([dataset[i]["haptic"] for i in range(len(dataset))]).double()
    torch.testing.assert_close(
        audio.mean(dim=(0, 3)), torch.zeros(2, F, dtype=torch.float64), atol=1e-5, rtol=0
    )
    torch.testing.assert_close(audio.std(dim=(0, 3), correction=0), torch.ones(2, F, dtype=torch.float64))
    torch.testing.assert_close(
        haptic.mean(dim=(0, 2)), torch.zeros(J, dtype=torch.float64), atol=1e-5, rtol=0
    )
    torch.testing.assert_close(haptic.std(dim=(0, 2), correction=0), torch.ones(J, dtype=torch.float64))


def test_constant_channel_uses_std_floor(features, fold):
    arrays = dict(features.arrays, haptic=np.zeros_like(features.arrays["haptic"]))
    flat = FeatureSet(
        arrays,
        features.objects,
        features.categories,
        features.executions,
        features.recording_ids,
        features.classes,
    )
    norm = fit_normalizers(flat, fold.train)
    np.testing.assert_array_equal(norm["haptic"].std, np.full((J, 1), 1e-6))
    assert torch.isfinite(FeatureDataset(flat, fold.train, norm)[0]["haptic"]).all()


def test_normalizer_round_trips_through_json(features, fold):
    norm = fit_normalizers(features, fold.train)
    for stats in norm.values():
        again = Standardizer.from_dict(json.loads(json.dumps(stats.as_dict())))
        np.testing.assert_array_equal(again.mean, stats.mean)
        np.testing.assert_array_equal(again.std, stats.std)


def test_train_order_is_deterministic_per_seed(features, fold):
    first = loader_order(features, fold, seed=0)
    assert sorted(first) == fold.train.tolist()
    assert first != fold.train.tolist()
    assert loader_order(features, fold, seed=0) == first
    assert loader_order(features, fold, seed=1) != first


def test_eval_loaders_keep_row_order(features, fold):
    dm = ExplorationDataModule(features, fold, batch_size=6)
    dm.setup("test")
    assert [i for b in dm.val_dataloader() for i in b["index"].tolist()] == fold.val.tolist()
    assert [i for b in dm.test_dataloader() for i in b["index"].tolist()] == fold.test.tolist()


@pytest.mark.parametrize("cuda", [False, True])
def test_loaders_pin_memory_only_where_cuda_is(features, fold, monkeypatch, cuda):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: cuda)
    dm = ExplorationDataModule(features, fold, pin_memory=True)
    dm.setup("fit")
    assert dm.train_dataloader().pin_memory is cuda
    assert (
        ExplorationDataModule(features, fold, pin_memory=False).loader("val", shuffle=False).pin_memory
        is False
    )


def test_workers_give_the_same_batches(features, fold):
    assert loader_order(features, fold, seed=3, num_workers=2) == loader_order(features, fold, seed=3)


def test_modality_subset(features, fold):
    dm = ExplorationDataModule(features, fold, modalities=["haptic"])
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert set(batch) == {"haptic", "label", "object", "execution", "index"}
    spec = dm.spec.as_dict()
    assert list(spec["modalities"]) == ["haptic"]
    assert list(spec["normalizer"]) == ["haptic"]
    with pytest.raises(ValueError, match="smell"):
        ExplorationDataModule(features, fold, modalities=["haptic", "smell"])


def test_spec(features, fold):
    spec = ExplorationDataModule(features, fold).spec.as_dict()
    assert spec["classes"] == features.classes
    assert spec["resolution"] == "recording"
    assert {name: m["shape"] for name, m in spec["modalities"].items()} == SHAPES
    assert spec["modalities"]["vision"]["dtype"] == "uint8"
    assert {name: m["rate_hz"] for name, m in spec["modalities"].items()} == features.rates_hz
    json.dumps(spec)


def test_memmapped_arrays_are_read_per_row_and_reopened_in_workers(features, fold, tmp_path):
    arrays = {}
    for name, array in features.arrays.items():
        np.save(tmp_path / f"{name}.npy", array)
        arrays[name] = np.load(tmp_path / f"{name}.npy", mmap_mode="r")
    mapped = FeatureSet(
        arrays,
        features.objects,
        features.categories,
        features.executions,
        features.recording_ids,
        features.classes,
    )
    dataset = FeatureDataset(mapped, fold.test, fit_normalizers(mapped, fold.train))
    reference = FeatureDataset(features, fold.test, fit_normalizers(features, fold.train))
    copy = pickle.loads(pickle.dumps(dataset))
    assert len(pickle.dumps(dataset)) < features.arrays["vision"].nbytes // 10
    assert isinstance(copy.arrays["vision"], np.memmap)
    for name in SHAPES:
        torch.testing.assert_close(copy[3][name], reference[3][name])


def test_bad_rows_are_rejected(features):
    with pytest.raises(ValueError, match=r"indices in \[0, 200\)"):
        FeatureDataset(features, np.array([0, 200]), {})
    with pytest.raises(ValueError, match="no normalizer statistics"):
        FeatureDataset(features, np.array([0, 1]), {})
