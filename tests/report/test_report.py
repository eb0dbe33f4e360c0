"""The report: tables, figures, time curves, combined behaviors and ablation, on fake run folders."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from sklearn.metrics import confusion_matrix, f1_score

from mmnet.evaluate import evaluate
from mmnet.report.combine import combine_behaviors
from mmnet.report.over_time import accuracy_over_time
from mmnet.report.runs import RUN_ROOTS, find_runs, newest_run
from mmnet.report.tables import metric_table
from mmnet.tasks.categorize import ablation
from mmnet.tasks.categorize.ablation import modality_ablation
from tests.processes import run_script

REPO = Path(__file__).resolve().parents[2]
CLASSES = ["ball", "can", "cup", "egg"]
FOLDS = 2
EXECUTIONS = 3
STEPS = 5


def write_fake_run(
    run_dir: Path, behavior: str, model: str, modalities: list[str], seed: int, duration_s: float = 1.2
) -> dict:
    """A finished run as `mmnet.run.train` leaves it, with random probabilities: returns its results.

    Fold k tests objects ``<class>_<k>`` (one per class), each explored ``EXECUTIONS`` times; the same
    objects and executions for every behavior, so that behaviors can be combined.
    """
    rng = np.random.default_rng(seed)
    (run_dir / ".hydra").mkdir(parents=True)
    config = {
        "behavior": {"name": behavior, "folder": behavior},
        "model": {"name": model, "modalities": modalities},
        "data": {"name": "fake"},
    }
    (run_dir / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
    folds = []
    for k in range(FOLDS):
        objects = [f"{c}_{k}" for c in CLASSES for _ in range(EXECUTIONS)]
        labels = np.repeat(np.arange(len(CLASSES)), EXECUTIONS)
        logits = rng.normal(size=(len(labels), STEPS, len(CLASSES)))
        logits[np.arange(len(labels)), :, labels] += np.linspace(0.0, 2.0, STEPS)  # better with time
        probs_over_time = torch.softmax(torch.tensor(logits, dtype=torch.float32), dim=-1)
        executions = [e + 1 for _ in CLASSES for e in range(EXECUTIONS)]
        predictions = {
            "classes": CLASSES,
            "objects": objects,
            "executions": executions,
            "recording_ids": [
                f"{o}/trial_1/exec_{e}/{behavior}" for o, e in zip(objects, executions, strict=True)
            ],
            "labels": torch.tensor(labels),
            "probs": probs_over_time[:, -1],
            "probs_over_time": probs_over_time,
            "time_s": torch.linspace(0.1, 1.0, STEPS) * duration_s,
        }
        (run_dir / f"fold{k}").mkdir()
        torch.save(predictions, run_dir / f"fold{k}" / "predictions.pt")
        predicted = probs_over_time[:, -1].argmax(-1).numpy()
        folds.append(
            {
                "fold": k,
                "test_objects": sorted(set(objects)),
                "val_objects": [],
                "accuracy": float((predicted == labels).mean()),
                "macro_f1": float(f1_score(labels, predicted, average="macro", zero_division=0)),
                "per_class_f1": f1_score(
                    labels, predicted, average=None, labels=range(len(CLASSES)), zero_division=0
                ).tolist(),
                "confusion": confusion_matrix(labels, predicted, labels=range(len(CLASSES))).tolist(),
            }
        )
    results = {"classes": CLASSES, "folds": folds, "behavior": behavior, "model": model, "data": "fake"}
    for key in ("accuracy", "macro_f1"):
        values = [f[key] for f in folds]
        results[key] = {"mean": float(np.mean(values)), "std": float(np.std(values)), "per_fold": values}
    (run_dir / "results.json").write_text(json.dumps(results))
    return results


SWEEP = [("tap", "fusion"), ("tap", "vision"), ("hold", "fusion"), ("hold", "vision")]
"""Job order differs from table order on purpose: rows hold, tap; columns vision, fusion."""


@pytest.fixture
def fake_sweep(tmp_path) -> Path:
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "multirun.yaml").write_text("hydra: {}\n")
    for job, (behavior, model) in enumerate(SWEEP):
        modalities = ["vision", "audio", "haptic"] if model == "fusion" else ["vision"]
        write_fake_run(sweep / f"{job}_{model}_{behavior}", behavior, model, modalities, seed=job)
    return sweep


def _results(sweep: Path, behavior: str, model: str) -> dict:
    job = SWEEP.index((behavior, model))
    return json.loads((sweep / f"{job}_{model}_{behavior}" / "results.json").read_text())


def _markdown_rows(text: str) -> list[list[str]]:
    rows = [line for line in text.splitlines() if line.startswith("|")]
    return [[cell.strip() for cell in row.strip("|").split("|")] for row in rows if "---" not in row]


def test_report_writes_every_file_of_a_sweep(fake_sweep, caplog):
    caplog.set_level(logging.INFO, logger="mmnet")
    written = evaluate(OmegaConf.create({"run_dir": str(fake_sweep), "ablation": True}))
    report = fake_sweep / "report"
    expected = {
        *(f"{m}_table.{ext}" for m in ("accuracy", "macro_f1") for ext in ("md", "csv")),
        "fscore_hold.png",
        "fscore_tap.png",
        *(f"confusion_{b}_{m}.png" for b, m in SWEEP),
        "accuracy_over_time.png",
        "accuracy_over_time.csv",
        "combined_behaviors.md",
        "combined_behaviors.csv",
        *(f"estimates_{b}_{m}.png" for b, m in SWEEP),
    }
    assert set(written) == expected
    for name in expected:
        assert (report / name).stat().st_size > 0, name
    # no temporary file left; the log beside the report
    assert sorted(p.name for p in report.iterdir()) == sorted(expected | {"evaluate.log"})
    assert "modality ablation skipped" in caplog.text  # fusion runs without checkpoints
    assert "modality ablation skipped" in (report / "evaluate.log").read_text()

    rows = _markdown_rows((report / "accuracy_table.md").read_text())
    assert rows[0] == ["behavior", "vision", "fusion"]
    assert [r[0] for r in rows[1:]] == ["hold", "tap"]
    per_fold = [f["accuracy"] for f in _results(fake_sweep, "tap", "fusion")["folds"]]
    mean, std = 100 * sum(per_fold) / 2, 100 * abs(per_fold[0] - per_fold[1]) / 2
    assert rows[2][2] == f"{mean:.1f} ± {std:.1f}"
    csv_rows = (report / "accuracy_table.csv").read_text().splitlines()
    assert csv_rows[0] == "behavior,vision_mean,vision_std,fusion_mean,fusion_std"
    assert float(csv_rows[2].split(",")[3]) == pytest.approx(mean, abs=1e-3)
    combined = (report / "combined_behaviors.md").read_text()
    assert "| vision | hold, tap | 24 |" in combined


def test_the_estimates_example_is_found_by_object_and_execution(fake_sweep):
    from mmnet.tasks.categorize.report import example_of

    run = next(r for r in find_runs(fake_sweep) if (r.behavior, r.model) == ("tap", "fusion"))
    predictions = {k: run.predictions(k) for k in run.folds}
    assert example_of(predictions, None) == (0, 0)
    fold, row = example_of(predictions, "can_1/2")
    assert (fold, predictions[fold]["objects"][row], predictions[fold]["executions"][row]) == (1, "can_1", 2)
    with pytest.raises(ValueError, match=r"eval.example='can_9/1'.*OBJECT/EXEC such as \['ball_0/1'"):
        example_of(predictions, "can_9/1")
    written = evaluate(
        OmegaConf.create({"run_dir": str(fake_sweep), "ablation": False, "eval": {"example": "can_1/2"}})
    )
    assert written["estimates_tap_fusion.png"].stat().st_size > 0


def test_accuracy_over_time_csv_matches_a_direct_count(fake_sweep):
    evaluate(OmegaConf.create({"run_dir": str(fake_sweep), "ablation": False}))
    lines = (fake_sweep / "report" / "accuracy_over_time.csv").read_text().splitlines()
    rows = [line.split(",") for line in lines[1:] if line.startswith("hold,vision,")]
    run = fake_sweep / "3_vision_hold"
    expected = np.zeros(STEPS)
    for k in range(FOLDS):
        p = torch.load(run / f"fold{k}" / "predictions.pt")
        for s in range(STEPS):
            hits = [int(p["probs_over_time"][i, s].argmax()) == int(p["labels"][i]) for i in range(12)]
            expected[s] += sum(hits) / len(hits) / FOLDS
    assert [float(r[4]) for r in rows] == pytest.approx(expected.tolist(), abs=1e-6)
    assert float(rows[-1][3]) == pytest.approx(1.2)


def _one_hot_probs(predicted: list[list[int]], n_classes: int = 3) -> torch.Tensor:
    """``[N, S, C]`` probabilities peaked (0.9) on ``predicted[n][s]``."""
    probs = torch.full((len(predicted), len(predicted[0]), n_classes), 0.1 / (n_classes - 1))
    for n, steps in enumerate(predicted):
        for s, c in enumerate(steps):
            probs[n, s, c] = 0.9
    return probs


def test_accuracy_over_time_is_the_mean_over_folds_of_each_steps_accuracy():
    fold0 = {"probs_over_time": _one_hot_probs([[1, 1, 0], [1, 1, 1]]), "labels": torch.tensor([0, 1])}
    fold1 = {
        "probs_over_time": _one_hot_probs([[0, 2, 2], [0, 0, 2], [0, 0, 2], [1, 1, 1]]),
        "labels": torch.tensor([2, 2, 2, 1]),
    }
    for fold in (fold0, fold1):
        fold["time_s"] = torch.tensor([0.4, 0.8, 1.2])
    curve = accuracy_over_time([fold0, fold1])
    # fold 0: 1/2, 1/2, 2/2; fold 1: 1/4, 2/4, 4/4
    assert curve.per_fold.tolist() == [[0.5, 0.5, 1.0], [0.25, 0.5, 1.0]]
    assert curve.accuracy.tolist() == pytest.approx([0.375, 0.5, 1.0])
    assert curve.time_s.tolist() == pytest.approx([0.4, 0.8, 1.2])


def _fold(objects, executions, labels, probs) -> dict:
    return {
        "classes": ["a", "b", "c"],
        "objects": objects,
        "executions": executions,
        "labels": torch.tensor(labels),
        "probs": torch.tensor(probs),
    }


def test_combining_behaviors_multiplies_the_probabilities_of_the_same_exploration():
    # Each behavior alone is right on one of the two shared explorations; their product is right on both.
    # ("o2", 9) exists for press only and is left out.
    press = _fold(
        ["o1", "o2", "o2"], [1, 1, 9], [1, 2, 2], [[0.5, 0.4, 0.1], [0.1, 0.3, 0.6], [0.0, 0.0, 1.0]]
    )
    shake = _fold(["o2", "o1"], [1, 1], [2, 1], [[0.05, 0.55, 0.4], [0.1, 0.6, 0.3]])
    combined = combine_behaviors({"press": {0: press}, "shake": {0: shake}})
    assert combined.behaviors == ("press", "shake")
    assert combined.examples.tolist() == [2]
    # o1: 0.05, 0.24, 0.03 -> b (right); o2: 0.005, 0.165, 0.24 -> c (right)
    assert combined.per_fold.tolist() == [1.0]
    assert combined.mean == 1.0


def test_combining_behaviors_rejects_disagreeing_labels_and_single_behaviors():
    a = _fold(["o1"], [1], [0], [[0.9, 0.05, 0.05]])
    b = _fold(["o1"], [1], [1], [[0.9, 0.05, 0.05]])
    with pytest.raises(ValueError, match="labels"):
        combine_behaviors({"press": {0: a}, "shake": {0: b}})
    with pytest.raises(ValueError, match="at least two behaviors"):
        combine_behaviors({"press": {0: a}})
    with pytest.raises(ValueError, match="share no"):
        combine_behaviors({"press": {0: a}, "shake": {1: a}})


def test_an_empty_or_missing_folder_is_an_error_naming_it(tmp_path):
    with pytest.raises(FileNotFoundError, match=str(tmp_path)):
        evaluate(OmegaConf.create({"run_dir": str(tmp_path), "ablation": False}))
    assert not (tmp_path / "report").exists()
    with pytest.raises(FileNotFoundError, match="nowhere"):
        find_runs(tmp_path / "nowhere")


class AudioOnlyModel(torch.nn.Module):
    """Right exactly when audio is among the modalities used (the label is hidden in the audio)."""

    hparams = {"model": {"modalities": ["vision", "audio"]}}

    def forward(self, batch, modalities=None):
        logits = torch.zeros(len(batch["label"]), 3)
        if "audio" in modalities:
            logits[torch.arange(len(batch["label"])), batch["audio"]] = 1.0
        else:
            logits[:, 2] = 1.0
        return logits


def _batches(labels: list[int]) -> list[dict]:
    return [
        {"audio": torch.tensor(labels), "vision": torch.zeros(len(labels)), "label": torch.tensor(labels)}
    ]


def test_modality_ablation_removes_each_modality(tmp_path):
    for k in range(2):
        (tmp_path / f"fold{k}" / "checkpoints").mkdir(parents=True)
        (tmp_path / f"fold{k}" / "checkpoints" / "best.ckpt").touch()
    rows = modality_ablation(
        tmp_path, {0: _batches([0, 1]), 1: _batches([2, 1, 0, 0])}, load_task=lambda _: AudioOnlyModel()
    )
    assert [(r.name, r.modalities) for r in rows] == [
        ("all", ("vision", "audio")),
        ("without vision", ("audio",)),
        ("without audio", ("vision",)),
    ]
    assert [r.per_fold.tolist() for r in rows] == [[1.0, 1.0], [1.0, 1.0], [0.0, 0.25]]
    with pytest.raises(FileNotFoundError, match="fold5"):
        modality_ablation(tmp_path, {5: _batches([0])}, load_task=lambda _: AudioOnlyModel())


def test_report_runs_the_ablation_when_checkpoints_and_data_exist(fake_sweep, monkeypatch):
    run = fake_sweep / "0_fusion_tap"
    for k in range(FOLDS):
        (run / f"fold{k}" / "checkpoints").mkdir()
        (run / f"fold{k}" / "checkpoints" / "best.ckpt").touch()
    monkeypatch.setattr(ablation, "_load_best", lambda _: AudioOnlyModel())
    asked = []

    def load_batches(run_dir, fold):
        asked.append((Path(run_dir).name, fold))
        return _batches([0, 1, 1])

    written = evaluate(OmegaConf.create({"run_dir": str(fake_sweep), "ablation": True}), load_batches)
    assert asked == [("0_fusion_tap", 0), ("0_fusion_tap", 1)]
    rows = _markdown_rows(written["modality_ablation.md"].read_text())
    assert rows[1:] == [
        ["tap", "fusion", "all", "vision audio haptic", "100.0 ± 0.0"],
        ["tap", "fusion", "without vision", "audio haptic", "100.0 ± 0.0"],
        ["tap", "fusion", "without audio", "vision haptic", "0.0 ± 0.0"],
        ["tap", "fusion", "without haptic", "vision audio", "100.0 ± 0.0"],
    ]


def test_runs_of_one_model_sharing_a_behavior_get_distinct_labels(tmp_path):
    write_fake_run(tmp_path / "a", "tap", "fusion", ["vision", "audio"], seed=0)
    write_fake_run(tmp_path / "b", "tap", "fusion", ["vision", "audio"], seed=1)
    config = tmp_path / "b" / ".hydra" / "config.yaml"
    cfg = yaml.safe_load(config.read_text())
    cfg["model"]["fusion"] = {"name": "late"}
    config.write_text(yaml.safe_dump(cfg))
    assert sorted(r.label for r in find_runs(tmp_path)) == ["fusion (a)", "fusion (b)"]
    cfg["model"]["fusion"] = {"name": "learned"}
    (tmp_path / "a" / ".hydra" / "config.yaml").write_text(yaml.safe_dump(cfg))
    assert sorted(r.label for r in find_runs(tmp_path)) == ["fusion (late)", "fusion (learned)"]


def test_runs_of_one_fusion_trained_differently_are_labelled_by_schedule_and_depth(tmp_path):
    settings = {"a": ("joint", 0), "b": ("joint", 2), "c": ("staged", 0), "d": ("late", 0)}
    for name, (schedule, depth) in settings.items():
        write_fake_run(tmp_path / name, "tap", "fusion", ["vision", "audio"], seed=0)
        config = tmp_path / name / ".hydra" / "config.yaml"
        cfg = yaml.safe_load(config.read_text())
        cfg["model"]["schedule"] = schedule
        cfg["model"]["fusion"] = {"name": "learned", "depth": depth}
        config.write_text(yaml.safe_dump(cfg))
    labels = {r.path.name: r.label for r in find_runs(tmp_path)}
    assert labels == {
        "a": "fusion (joint, depth 0)",
        "b": "fusion (joint, depth 2)",
        "c": "fusion (staged, depth 0)",
        "d": "fusion (late)",
    }
    table = metric_table(find_runs(tmp_path), "accuracy").to_markdown()
    assert "fusion (staged, depth 0)" in next(line for line in table.splitlines() if line.startswith("|"))


def test_the_config_composes_and_rejects_misspelt_keys(fake_sweep):
    import mmnet.config  # noqa: F401  (registers the schemas)

    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        cfg = compose(config_name="evaluate", overrides=[f"run_dir={fake_sweep}"])
        assert cfg.ablation is True
        with pytest.raises(Exception, match="ablaton"):
            compose(config_name="evaluate", overrides=[f"run_dir={fake_sweep}", "ablaton=false"])


def test_the_entry_point_writes_the_report_and_nothing_elsewhere(fake_sweep, tmp_path):
    run = fake_sweep / "3_vision_hold"
    out = subprocess.run(
        [sys.executable, str(REPO / "evaluate.py"), f"run_dir={run}", "ablation=false"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert "accuracy_table.md" in {p.name for p in (run / "report").iterdir()}
    assert "| hold |" in out.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep"]  # no outputs/ folder


def test_a_mistyped_or_missing_run_folder_is_an_error_that_writes_nothing(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    for args, message in (
        ([f"run_dir={tmp_path / 'typo'}"], f"Error: run folder {tmp_path / 'typo'} does not exist"),
        (
            [],
            "Error: no results.json under outputs/ or multirun/ here: give the run or sweep folder to report"
            " on (run_dir=...)",
        ),
    ):
        done = run_script(REPO / "evaluate.py", *args, cwd=tmp_path, env=env)
        assert done.returncode == 1, done.stderr
        assert done.stderr.strip() == message
    assert list(tmp_path.iterdir()) == []


def _finished(run: Path, at: float, mode: str | None = None) -> Path:
    """A run folder whose results.json was written at ``at`` (seconds), with Hydra's mode when given."""
    run.mkdir(parents=True)
    if mode:
        (run / ".hydra").mkdir()
        (run / ".hydra" / "hydra.yaml").write_text(f"hydra:\n  mode: {mode}\n")
    (run / "results.json").write_text("{}")
    os.utime(run / "results.json", (at, at))
    return run


def test_without_run_dir_the_newest_results_are_reported_whole_sweeps_for_their_jobs(tmp_path):
    """`newest_run` picks the newest results.json under outputs/ and multirun/; a job of a multirun stands
    for its sweep: the nearest folder above it with multirun.yaml (a sweep whose subdir is nested), else its
    parent (an Optuna search), never a folder above the root; a single run stands for itself."""
    sweep = tmp_path / "multirun" / "categorize" / "synth" / "2026-12-24_02-00-00"
    sweep.mkdir(parents=True)
    (sweep / "multirun.yaml").write_text("hydra: {}\n")
    _finished(sweep / "fusion" / "0_shake", at=100, mode="MULTIRUN")
    search = tmp_path / "multirun" / "search" / "fusion_shake"
    _finished(search / "trial_ab12", at=90, mode="MULTIRUN")
    run = _finished(
        tmp_path / "outputs" / "categorize" / "synth" / "fusion" / "shake" / "t", at=80, mode="RUN"
    )
    roots = [tmp_path / "outputs", tmp_path / "multirun"]
    assert newest_run(roots) == sweep
    os.utime(run / "results.json", (110, 110))
    assert newest_run(roots) == run
    os.utime(search / "trial_ab12" / "results.json", (120, 120))
    assert newest_run(roots) == search
    (tmp_path / "multirun.yaml").write_text("hydra: {}\n")  # above the roots: not a sweep of theirs
    assert newest_run(roots) == search
    with pytest.raises(FileNotFoundError, match="no results.json under"):
        newest_run([tmp_path / "nothing"])


def test_evaluate_without_run_dir_reports_on_the_newest_run_here(fake_sweep, tmp_path, monkeypatch):
    older = tmp_path / "outputs" / "older"
    write_fake_run(older, "tap", "vision", ["vision"], seed=9)
    os.utime(older / "results.json", (0, 0))
    (tmp_path / "multirun").mkdir()
    fake_sweep.rename(tmp_path / "multirun" / "sweep")
    for job in (tmp_path / "multirun" / "sweep").glob("*_*"):
        (job / ".hydra").mkdir(exist_ok=True)
        (job / ".hydra" / "hydra.yaml").write_text("hydra:\n  mode: MULTIRUN\n")
    monkeypatch.chdir(tmp_path)
    written = evaluate(OmegaConf.create({"run_dir": None, "ablation": False}))
    assert {p.parent for p in written.values()} == {Path("multirun/sweep/report")}
    assert not (older / "report").exists()


def test_the_run_roots_are_where_train_writes_runs_and_sweeps():
    hydra = OmegaConf.to_container(OmegaConf.load(REPO / "conf" / "train.yaml"), resolve=False)["hydra"]
    assert (hydra["run"]["dir"].split("/")[0], hydra["sweep"]["dir"].split("/")[0]) == RUN_ROOTS
