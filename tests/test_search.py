"""The hyper-parameter search (``hparams_search=fusion_optuna``): it maximises the validation accuracy,
and a search killed in the middle of a trial resumes it in its folder, reusing its finished folds."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import optuna
import torch
from optuna.distributions import UniformDistribution
from optuna.trial import TrialState

from hydra_plugins.mmnet_sweepers.resuming_optuna import resume_study
from mmnet.run import objective
from tests.processes import run_script
from tests.test_train_entry import SMALL_MODEL, _tiny_overrides

TRAIN = Path(__file__).resolve().parents[1] / "train.py"


def test_a_stale_running_trial_fails_and_its_parameters_are_asked_again(tmp_path):
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    assert resume_study(storage, "s", 5) == (5, 0)  # no study yet
    study = optuna.create_study(study_name="s", storage=storage, direction="maximize")
    done = study.ask({"x": UniformDistribution(0.0, 1.0)})
    study.tell(done, 0.5)
    killed = study.ask({"x": UniformDistribution(0.0, 1.0)})  # a search killed during this trial
    assert resume_study(storage, "s", 5) == (4, 2)
    study = optuna.load_study(study_name="s", storage=storage)
    assert [t.state for t in study.trials] == [TrialState.COMPLETE, TrialState.FAIL, TrialState.WAITING]
    again = study.ask({"x": UniformDistribution(0.0, 1.0)})
    assert again.params == killed.params
    assert resume_study(storage, "s", 1) == (0, 3)


def test_the_objective_is_the_validation_accuracy_only():
    results = {"accuracy": {"mean": 0.9}, "val_accuracy": {"mean": 0.4}}
    assert objective(results) == 0.4
    assert objective({"accuracy": {"mean": 0.9}}) is None and objective({}) is None


def _search(tiny_root, tmp_path, n_trials: int) -> str:
    overrides = [
        *_tiny_overrides(tiny_root, tmp_path / "cache"),
        *SMALL_MODEL,
        "trainer.max_epochs=1",
        "behavior=hold",
        "cv.folds=[0]",
        "hparams_search=fusion_optuna",
        f"hydra.sweeper.n_trials={n_trials}",
        f"hydra.sweep.dir={tmp_path / 'search'}",
    ]
    done = run_script(TRAIN, "-m", *overrides, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout + done.stderr


def test_a_killed_search_resumes_its_interrupted_trial_and_keeps_finished_folds(tiny_root, tmp_path):
    _search(tiny_root, tmp_path, n_trials=2)
    search = tmp_path / "search"
    trials = sorted(p for p in search.iterdir() if p.name.startswith("trial_"))
    assert len(trials) == 2
    for trial in trials:
        results = json.loads((trial / "results.json").read_text())
        assert results["val_accuracy"]["per_fold"] == [results["folds"][0]["val"]["accuracy"]]
        val = torch.load(trial / "fold0" / "val_predictions.pt", weights_only=True)
        test = torch.load(trial / "fold0" / "predictions.pt", weights_only=True)
        assert set(val["objects"]) == set(results["folds"][0]["val_objects"])
        assert not set(val["objects"]) & set(test["objects"])  # validation never scores a test object
    finished = {t.name: (t / "fold0" / "metrics.json").read_bytes() for t in trials}
    with sqlite3.connect(search / "study.db") as db:  # as if killed while trial 1 ran, its fold done
        db.execute("UPDATE trials SET state = 'RUNNING', datetime_complete = NULL WHERE number = 1")
    log = _search(tiny_root, tmp_path, n_trials=2)
    assert "1 interrupted one(s) asked again" in log and "fold 0 finished before" in log
    assert sorted(p.name for p in search.iterdir() if p.name.startswith("trial_")) == sorted(finished)
    assert {t.name: (t / "fold0" / "metrics.json").read_bytes() for t in trials} == finished
    study = optuna.load_study(study_name="fusion_hold", storage=f"sqlite:///{search / 'study.db'}")
    states = [t.state for t in study.trials]
    assert states == [TrialState.COMPLETE, TrialState.FAIL, TrialState.COMPLETE]
    assert study.trials[2].params == study.trials[1].params
