"""The segmentation job end to end on tiny synthetic cereal data: classical and neural models, outputs,
resume, the grammar, fusion, the report."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

import mmnet.config  # noqa: F401
from mmnet.data.cereal.layout import CLASSES
from mmnet.evaluate import evaluate
from mmnet.run import train
from mmnet.tasks.segment.grammar import cereal_grammar
from tests.configs import compose_train, on_existing_data

FAST_HMM = ["model.hmm.iterations=3"]
FAST_NEURAL = [
    "trainer.max_epochs=1",
    "model.encoder.hidden=8",
    "model.encoder.layers=2",
    "model.frame_stride=8",
]


def _cfg(root, cache, overrides):
    return compose_train([*on_existing_data("segment", root, cache), "cv.k=3", "cv.folds=[0]", *overrides])


def test_segment_task_composes_its_data_model_and_folds():
    cfg = compose_train(["task=segment"])
    composed = (cfg.data.layout, cfg.model.name, cfg.cv.kind, cfg.task.label)
    assert composed == ("cereal", "hmm", "group", "a5_d")
    assert compose_train(["task=segment", "model=ctc"]).model.head == "ctc"
    assert compose_train([]).data.layout == "cy101"  # the default task is untouched
    with pytest.raises(ConfigCompositionException) as error:
        compose_train(["task=segment", "data.features.pos=d"])
    assert "pos" in str(error.value.__cause__ or error.value)


def test_classical_hmm_run_writes_every_output_and_resumes(cereal_runs_root, tmp_path):
    cfg = _cfg(cereal_runs_root, tmp_path / "cache", FAST_HMM)
    results = train(cfg, tmp_path / "run")
    fold = tmp_path / "run" / "fold0"
    metrics = json.loads((fold / "metrics.json").read_text())
    for key in ("frame_accuracy", "edit", "f1@10", "f1@25", "f1@50", "isolated_accuracy"):
        assert key in results and key in metrics
    assert 0.0 <= metrics["frame_accuracy"] <= 1.0 and 0.0 <= metrics["isolated_accuracy"] <= 1.0
    assert np.allclose(np.asarray(metrics["frame_confusion"]).sum(1)[[0, 1, 6]], 1.0)
    predictions = torch.load(fold / "predictions.pt", weights_only=True)
    assert predictions["classes"] == list(CLASSES)
    assert {f["id"] for f in predictions["frames"]} == {"s01/r01", "s01/r02"}  # fold 0 tests subject s01
    for f in predictions["frames"]:
        assert f["pred"].shape == f["true"].shape and len(f["times_s"]) == len(f["true"])
    assert (fold / "hmms.pt").is_file()
    (fold / "hmms.pt").unlink()
    assert train(cfg, tmp_path / "run") == results  # the finished fold is reused, not retrained
    assert not (fold / "hmms.pt").exists()


def _collapsed(labels) -> list[str]:
    out = [int(labels[0])]
    out += [int(b) for a, b in zip(labels[:-1], labels[1:], strict=True) if a != b]
    return [CLASSES[i] for i in out]


def _accepted(names: list[str]) -> bool:
    network = cereal_grammar(CLASSES)
    current = {n for n in network.starts if CLASSES[network.labels[n]] == names[0]}
    for name in names[1:]:
        current = {b for a, b in network.edges if a in current and CLASSES[network.labels[b]] == name}
    return bool(current)


def test_grammar_constrained_decoding_obeys_the_grammar_with_learned_late_fusion(cereal_runs_root, tmp_path):
    overrides = [*FAST_HMM, "model.modalities=[audio,pose]", "model.fusion=learned", "model.hmm.grammar=true"]
    train(_cfg(cereal_runs_root, tmp_path / "cache", overrides), tmp_path / "run")
    predictions = torch.load(tmp_path / "run" / "fold0" / "predictions.pt", weights_only=True)
    for f in predictions["frames"]:
        assert _accepted(_collapsed(f["pred"].numpy()))
    saved = torch.load(tmp_path / "run" / "fold0" / "hmms.pt", weights_only=False)
    assert [p["spec"]["modalities"] for p in saved["parts"]] == [("audio",), ("pose",)]
    assert saved["weights"][0] == 1.0 and saved["weights"][1] > 0


@pytest.mark.parametrize(
    "model",
    [
        ["model=hmm_neural"],
        ["model=hmm_neural", "model.supervision=transcript"],
        ["model=ctc", "model.restarts=1"],
    ],
)
def test_neural_models_train_select_and_decode(cereal_runs_root, tmp_path, model):
    results = train(_cfg(cereal_runs_root, tmp_path / "cache", [*model, *FAST_NEURAL]), tmp_path / "run")
    fold = tmp_path / "run" / "fold0"
    assert (fold / "checkpoints" / "best.ckpt").is_file() and (fold / "checkpoints" / "last.ckpt").is_file()
    assert 0.0 <= results["frame_accuracy"]["mean"] <= 1.0 and "isolated_accuracy" not in results
    predictions = torch.load(fold / "predictions.pt", weights_only=True)
    for f in predictions["frames"]:
        assert f["pred"].shape == f["true"].shape and int(f["pred"].min()) >= 0


def test_restarts_train_apart_and_the_validation_transcripts_pick_one(cereal_runs_root, tmp_path):
    cache = tmp_path / "cache"
    assert compose_train(["task=segment", "model=ctc"]).model.restarts == 2
    train(_cfg(cereal_runs_root, cache, ["model=ctc", *FAST_NEURAL]), tmp_path / "run")
    fold = tmp_path / "run" / "fold0"
    record = json.loads((fold / "restarts.json").read_text())
    assert record["criterion"] == "transcript edit" and len(record["scores"]) == 2
    assert record["chosen"] == int(np.argmax(record["scores"]))
    weights = [
        torch.load(fold / f"restart{r}" / "checkpoints" / "best.ckpt", weights_only=False)["state_dict"]
        for r in range(2)
    ]
    assert any(not torch.equal(weights[0][k], weights[1][k]) for k in weights[0])  # other seeds
    train(_cfg(cereal_runs_root, cache, ["model=ctc", "model.restarts=1", *FAST_NEURAL]), tmp_path / "one")
    single = torch.load(tmp_path / "one" / "fold0" / "checkpoints" / "best.ckpt", weights_only=False)
    assert all(torch.equal(single["state_dict"][k], v) for k, v in weights[0].items())  # restart 0 = one run


def test_neural_late_fusion_is_refused_with_a_clear_error(cereal_runs_root, tmp_path):
    cfg = _cfg(cereal_runs_root, tmp_path / "cache", ["model=ctc", "model.fusion=late", *FAST_NEURAL])
    with pytest.raises(ValueError, match="model.fusion='late'"):
        train(cfg, tmp_path / "run")


def test_evaluate_writes_the_segmentation_report(cereal_runs_root, tmp_path):
    train(_cfg(cereal_runs_root, tmp_path / "cache", FAST_HMM), tmp_path / "sweep" / "0_hmm")
    written = evaluate(OmegaConf.create({"run_dir": str(tmp_path / "sweep"), "ablation": False}))
    for name in (
        "segmentation_table.md",
        "isolated_per_class.csv",
        "frame_per_class.md",
        "confusion_isolated_hmm_audio_a5.png",
        "confusion_frames_hmm_audio_a5.md",
        "timeline_hmm_audio_a5_fold0.png",
    ):
        assert name in written and written[name].is_file(), name
    table = written["segmentation_table.md"].read_text()
    assert "| hmm audio a5 |" in table
    results = json.loads((tmp_path / "sweep" / "0_hmm" / "results.json").read_text())
    lines = written["segmentation_folds.md"].read_text().splitlines()
    fold0 = next(line for line in lines if "| 0 |" in line)
    cells = [c.strip() for c in fold0.strip("|").split("|")]
    assert cells[:2] == ["hmm audio a5", "0"]
    assert float(cells[2]) == pytest.approx(100 * results["folds"][0]["frame_accuracy"], abs=0.05)
    assert float(cells[3]) == pytest.approx(results["folds"][0]["edit"], abs=0.05)


def test_too_few_subjects_say_the_minimum_and_how_to_get_it(cereal_runs_root, tmp_path):
    cfg = compose_train([*on_existing_data("segment", cereal_runs_root, tmp_path / "cache"), "cv.k=4"])
    with pytest.raises(
        ValueError, match=r"subject folds: 4-fold .* at least 4 distinct groups, got 3: .*cv=random10"
    ):
        train(cfg, tmp_path / "run")
