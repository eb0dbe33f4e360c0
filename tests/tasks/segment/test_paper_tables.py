"""Paper 000's remaining tables on tiny data: the 3-class problem (Table III), isolated accuracy against
the number of audio coefficients (Fig. 6), the paper's average accuracy, and the random-split protocol."""

from __future__ import annotations

import json

import numpy as np
import pytest
from omegaconf import OmegaConf

import mmnet.config  # noqa: F401
from mmnet.data.cereal.features import RecordingFeatures, relabelled
from mmnet.data.cereal.layout import CLASSES, LABEL_SETS
from mmnet.evaluate import evaluate
from mmnet.report.plots import row_normalised
from mmnet.run import train
from mmnet.tasks.segment.job import isolated_metrics
from tests.configs import compose_train, on_existing_data

FAST = ["model.hmm.iterations=3", "cv.k=3", "cv.folds=[0]"]


def _cfg(root, cache, overrides):
    return compose_train([*on_existing_data("segment", root, cache), *FAST, *overrides])


def test_the_average_accuracy_is_the_mean_of_the_confusion_diagonal():
    true = np.array([0, 0, 0, 0, 1, 1, 2])
    pred = np.array([0, 0, 0, 1, 1, 0, 2])
    metrics = isolated_metrics({"true": true, "pred": pred}, n_classes=4)  # class 3 never tested
    assert metrics["isolated_accuracy"] == pytest.approx(5 / 7)
    assert metrics["isolated_average_accuracy"] == pytest.approx((3 / 4 + 1 / 2 + 1) / 3)


def test_the_pour_labels_keep_both_pours_and_make_the_rest_garbage():
    labels = np.arange(len(CLASSES))
    recording = RecordingFeatures(
        "s/r", "s", labels * 1.0, np.zeros((7, 39)), np.zeros((7, 1, 3)), (), labels
    )
    pour = LABEL_SETS["pour"]
    names = [pour[i] for i in relabelled(recording, pour).labels]
    assert names == [c if c in ("pour milk", "pour cereals") else "garbage" for c in CLASSES]


def test_table_iii_three_classes_from_pose_pairs(cereal_runs_root, tmp_path):
    overrides = ["data.labels=pour", "model.modalities=[pose]", "data.features.pose=d+theta"]
    results = train(_cfg(cereal_runs_root, tmp_path / "cache", overrides), tmp_path / "sweep" / "run")
    assert results["classes"] == ["pour milk", "pour cereals", "garbage"]
    fold = json.loads((tmp_path / "sweep" / "run" / "fold0" / "metrics.json").read_text())
    confusion = np.asarray(fold["isolated_confusion"])
    assert confusion.shape == (3, 3)
    tested = confusion.sum(1) > 0
    expected = np.diag(row_normalised(confusion))[tested].mean()
    assert fold["isolated_average_accuracy"] == pytest.approx(expected)
    table = evaluate(OmegaConf.create({"run_dir": str(tmp_path / "sweep"), "ablation": False}))
    assert "| hmm pose d+theta 3 classes |" in table["segmentation_table.md"].read_text()


def test_fig6_sweep_of_audio_coefficients(cereal_runs_root, tmp_path):
    for n in (3, 5):
        cfg = _cfg(cereal_runs_root, tmp_path / "cache", [f"data.features.audio_coefficients={n}"])
        train(cfg, tmp_path / "sweep" / f"a{n}")
    written = evaluate(OmegaConf.create({"run_dir": str(tmp_path / "sweep"), "ablation": False}))
    text = written["audio_coefficients.md"].read_text()
    assert "hmm audio:" in text and "| 3 |" in text and "| 5 |" in text
    assert written["audio_coefficients.png"].stat().st_size > 0
    rows = written["audio_coefficients.csv"].read_text().splitlines()
    assert [r.split(",")[1] for r in rows[1:]] == ["3", "5"]


def test_the_papers_random_splits_are_labelled_in_the_table(cereal_runs_root, tmp_path):
    overrides = ["cv=random10", "cv.repeats=2", "cv.folds=[0]"]
    cfg = compose_train(
        [
            *on_existing_data("segment", cereal_runs_root, tmp_path / "cache"),
            "model.hmm.iterations=3",
            *overrides,
        ]
    )
    train(cfg, tmp_path / "sweep" / "run")
    table = evaluate(OmegaConf.create({"run_dir": str(tmp_path / "sweep"), "ablation": False}))
    assert "| hmm audio a5 random splits |" in table["segmentation_table.md"].read_text()
