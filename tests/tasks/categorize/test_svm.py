"""The SVM baseline (model=svm): its fold pieces, and a tiny run end to end through train and evaluate."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from mmnet.data.cy101.handcrafted import HandcraftedFeatures
from mmnet.evaluate import evaluate
from mmnet.run import train
from mmnet.tasks.categorize.svm import combine, object_splits, vision_vectors
from tests.configs import compose_train
from tests.test_train_entry import _tiny_overrides

TINY_SVM = ["model=svm", "model.features.words=16", "model.features.sift_keypoints=20", "model.C=[0.1,10]"]


@pytest.fixture(scope="module")
def svm_run(tiny_root, tmp_path_factory):
    """model=svm on hold, folds 0 and 1, with its config saved where Hydra would save it."""
    run = tmp_path_factory.mktemp("runs") / "svm_hold"
    cache = tmp_path_factory.mktemp("cache")
    cfg = compose_train([*_tiny_overrides(tiny_root, cache), *TINY_SVM, "behavior=hold", "cv.folds=[0,1]"])
    results = train(cfg, run)
    (run / ".hydra").mkdir()
    OmegaConf.save(cfg, run / ".hydra" / "config.yaml")
    return run, results, cache


def test_object_splits_hold_out_one_training_object_of_every_category():
    objects = [f"{c}_{k}" for c in ("a", "b") for k in "xyz" for _ in range(2)]  # 2 executions each
    categories = [o[0] for o in objects]
    splits = object_splits(objects, categories)
    assert len(splits) == 3
    for j, (fit, held) in enumerate(splits):
        assert sorted({objects[i] for i in held}) == [f"a_{'xyz'[j]}", f"b_{'xyz'[j]}"]
        assert not {objects[i] for i in fit} & {objects[i] for i in held}
    assert sorted(np.concatenate([h for _, h in splits]).tolist()) == list(range(12))
    # b has one training object: the split that holds it out would fit without b, and is left out
    (fit, held), *others = object_splits(["a_x", "a_y", "b_x"], ["a", "a", "b"])
    assert (fit.tolist(), held.tolist(), others) == ([0, 2], [1], [])


def test_the_combination_weights_each_modality_by_its_accuracy():
    p = {"vision": np.array([[1.0, 0.0]]), "audio": np.array([[0.0, 1.0]])}
    np.testing.assert_allclose(combine(p, {"vision": 0.6, "audio": 0.2}), [[0.75, 0.25]])
    np.testing.assert_allclose(combine(p, {"vision": 0.0, "audio": float("nan")}), [[0.5, 0.5]])


def test_truncated_vision_repeats_the_last_kept_frame_and_stops_flowing():
    settings = HandcraftedFeatures(words=3, flow_time_bins=1, hellinger=False)
    counts = np.zeros((1, 10, 3), np.int32)
    counts[0, :5, 0] = 1
    counts[0, 5:, 2] = 1
    flow = np.ones((1, 9, 8), np.float32)
    full = vision_vectors(counts, flow, settings)
    np.testing.assert_allclose(full[0, :3], [0.5, 0, 0.5])
    np.testing.assert_allclose(full[0, 3:], np.ones(8))
    half = vision_vectors(counts, flow, settings, 0.5)  # frames 0-4 kept, frame 4 repeated
    np.testing.assert_allclose(half[0, :3], [1, 0, 0])
    np.testing.assert_allclose(half[0, 3:], np.full(8, 4 / 9))  # 4 moving pairs of 9


def test_a_tiny_svm_run_writes_the_networks_outputs(svm_run):
    run, results, cache = svm_run
    assert [f["fold"] for f in results["folds"]] == [0, 1]
    assert json.loads((run / "results.json").read_text()) == results
    assert results["model"] == "svm" and 0.0 <= results["accuracy"]["mean"] <= 1.0
    assert {"accuracy_vision", "accuracy_audio", "accuracy_haptic"} <= set(results)
    for k in (0, 1):
        fold = run / f"fold{k}"
        assert not (fold / "checkpoints").exists()
        assert list((fold / "tb").glob("events.out.tfevents.*"))
        predictions = torch.load(fold / "predictions.pt", weights_only=True)
        assert predictions["probs"].shape == (3, 3) and predictions["probs_over_time"].shape == (3, 10, 3)
        torch.testing.assert_close(predictions["probs"].sum(-1), torch.ones(3))
        torch.testing.assert_close(predictions["probs_over_time"][:, -1], predictions["probs"])
        assert sorted(predictions["objects"]) == sorted(results["folds"][k]["test_objects"])
        metrics = json.loads((fold / "metrics.json").read_text())
        assert metrics["accuracy"] == results["folds"][k]["accuracy"]
        for m in ("vision", "audio", "haptic"):
            chosen = metrics["svm"][m]
            assert chosen["kernel"] in ("linear", "rbf") and chosen["C"] in (0.1, 10.0)
            assert chosen["selected_on"] == "validation objects"
            assert chosen["selection_accuracy"] == max(chosen["grid"].values())
            assert 0.0 <= chosen["weight"] <= 1.0 and predictions["weights"][m] == chosen["weight"]
        assert metrics["svm"]["vision"]["dims"] == 16 + 8 * 10
        assert (metrics["svm"]["audio"]["dims"], metrics["svm"]["haptic"]["dims"]) == (100, 70)
    assert len(list(cache.rglob("handcrafted/*/descriptors.npy"))) == 1


def test_evaluate_puts_the_svm_in_its_own_column(svm_run):
    run, _, _ = svm_run
    written = evaluate(OmegaConf.create({"run_dir": str(run), "ablation": True}))
    table = (run / "report" / "accuracy_table.md").read_text()
    assert "| behavior | svm |" in table and "| hold |" in table
    assert {"accuracy_over_time.csv", "confusion_hold_svm.png"} <= set(written)
    assert "modality_ablation.md" not in written  # no checkpoints: nothing to ablate


def test_a_vision_only_behavior_fits_the_vision_svm_alone(tiny_root, tmp_path):
    cfg = compose_train(
        [*_tiny_overrides(tiny_root, tmp_path / "cache"), *TINY_SVM, "behavior=look", "cv.folds=[0]"]
    )
    results = train(cfg, tmp_path / "run")
    assert "accuracy_vision" in results and "accuracy_audio" not in results


def test_without_validation_objects_the_settings_are_cross_validated_on_the_training_objects(
    tiny_root, tmp_path
):
    overrides = [*_tiny_overrides(tiny_root, tmp_path / "cache"), *TINY_SVM, "behavior=hold", "cv.folds=[0]"]
    train(compose_train([*overrides, "cv.validation=none"]), tmp_path / "run")
    metrics = json.loads((tmp_path / "run" / "fold0" / "metrics.json").read_text())
    assert metrics["val_objects"] == [] and "val" not in metrics
    for chosen in metrics["svm"].values():
        assert chosen["selected_on"] == "training objects, cross-validated"
        assert chosen["weight"] == chosen["selection_accuracy"] == max(chosen["grid"].values())


def test_the_same_seed_gives_the_same_svm_fold(svm_run, tiny_root, tmp_path):
    run, results, cache = svm_run
    overrides = [*_tiny_overrides(tiny_root, cache), *TINY_SVM, "behavior=hold", "cv.folds=[0]"]
    again = train(compose_train(overrides), tmp_path / "again")
    assert again["folds"][0] == results["folds"][0]
    first = torch.load(run / "fold0" / "predictions.pt", weights_only=True)["probs_over_time"]
    second = torch.load(tmp_path / "again" / "fold0" / "predictions.pt", weights_only=True)["probs_over_time"]
    torch.testing.assert_close(first, second, rtol=0, atol=0)
