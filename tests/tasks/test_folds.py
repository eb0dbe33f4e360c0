"""The one fold loop: every fold in order, finished folds reused, results only when every fold reports."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from mmnet.tasks.folds import cross_validate, finished_metrics, summarize


class FakeJob:
    """A `FamilyJob` without training: fold ``k``'s metrics are simple functions of ``k``."""

    name = "fake"

    cfg = OmegaConf.create(
        {
            "task": {"name": "fake"},
            "data": {"name": "none"},
            "seed": 0,
            "trainer": {"max_epochs": 1},
            "model": {"name": "fake"},
            "optim": {"lr": 0.1},
        }
    )

    def __init__(self, folds: list[int], none_for: tuple[int, ...] = (), offset: float = 0.0):
        self.folds = folds
        self.none_for = set(none_for)
        self.offset = offset
        self.calls: list[int] = []
        self.prepared: list[Path] = []
        self.results_calls: list[list[dict]] = []

    def prepare(self, run_dir: Path) -> list[int]:
        assert run_dir.is_dir()
        self.prepared.append(run_dir)
        return list(self.folds)

    def run_fold(self, index: int, fold_dir: Path) -> dict | None:
        assert fold_dir.is_dir()
        assert fold_dir.name == f"fold{index}"
        self.calls.append(index)
        if index in self.none_for:
            return None
        return {"accuracy": 0.5 + 0.1 * index + self.offset, "loss": 1.0 / (index + 1), "index": index}

    def results(self, per_fold: list[dict]) -> dict:
        self.results_calls.append(per_fold)
        return {"folds": [f["index"] for f in per_fold], **summarize(per_fold, ["accuracy", "loss"])}

    def describe(self, results: dict) -> str:
        return f"fake accuracy {results['accuracy']['mean']:.3f}"


def _metrics(run_dir: Path, index: int) -> dict:
    return json.loads((run_dir / f"fold{index}" / "metrics.json").read_text())


def test_runs_every_fold_in_prepare_order_and_writes_results(tmp_path):
    run_dir = tmp_path / "runs" / "a"  # created by the loop
    job = FakeJob([3, 0, 2])
    results = cross_validate(job, run_dir)
    assert job.prepared == [run_dir]
    assert job.calls == [3, 0, 2]
    assert [f["index"] for f in job.results_calls[0]] == [3, 0, 2]
    for k in (3, 0, 2):
        assert _metrics(run_dir, k) == {"accuracy": 0.5 + 0.1 * k, "loss": 1.0 / (k + 1), "index": k}
    assert not (run_dir / "fold1").exists()
    on_disk = json.loads((run_dir / "results.json").read_text())
    assert on_disk == results
    assert results["task"] == "fake"
    assert set(results) == {"task", "folds", "accuracy", "loss"}
    assert results["folds"] == [3, 0, 2]
    assert results["accuracy"]["per_fold"] == pytest.approx([0.8, 0.5, 0.7])
    assert results["accuracy"]["mean"] == pytest.approx(np.mean([0.8, 0.5, 0.7]))
    # no temporary file is left anywhere
    assert not [p for p in run_dir.rglob(".*")]


def test_second_call_reuses_finished_folds(tmp_path):
    first = cross_validate(FakeJob([0, 1, 2]), tmp_path)
    again = FakeJob([0, 1, 2], offset=100.0)  # it would report other metrics if any fold ran again
    second = cross_validate(again, tmp_path)
    assert again.calls == []
    assert second == first
    assert json.loads((tmp_path / "results.json").read_text()) == first
    assert [f["index"] for f in again.results_calls[0]] == [0, 1, 2]


def test_only_the_missing_fold_runs_again(tmp_path):
    first = cross_validate(FakeJob([0, 1, 2]), tmp_path)
    (tmp_path / "fold1" / "metrics.json").unlink()
    again = FakeJob([0, 1, 2], offset=1.0)
    second = cross_validate(again, tmp_path)
    assert again.calls == [1]
    assert _metrics(tmp_path, 1)["accuracy"] == pytest.approx(0.6 + 1.0)
    assert _metrics(tmp_path, 0) == {"accuracy": 0.5, "loss": 1.0, "index": 0}
    assert second["accuracy"]["per_fold"] == pytest.approx([0.5, 1.6, 0.7])
    assert second["loss"] == first["loss"]
    assert json.loads((tmp_path / "results.json").read_text()) == second


def test_nothing_to_train_returns_empty_and_writes_no_results(tmp_path):
    job = FakeJob([])
    assert cross_validate(job, tmp_path) == {}
    assert job.prepared == [tmp_path]
    assert job.calls == []
    assert job.results_calls == []
    assert not (tmp_path / "results.json").exists()


def test_a_fold_without_metrics_runs_the_later_folds_but_writes_no_results(tmp_path):
    job = FakeJob([0, 1, 2], none_for=(1,))
    assert cross_validate(job, tmp_path) == {}
    assert job.calls == [0, 1, 2]  # every rank takes part in every fold
    assert job.results_calls == []
    assert not (tmp_path / "results.json").exists()
    assert (tmp_path / "fold1").is_dir()
    assert not (tmp_path / "fold1" / "metrics.json").exists()
    assert _metrics(tmp_path, 2)["index"] == 2


def test_non_zero_rank_runs_every_fold_and_writes_nothing(tmp_path):
    job = FakeJob([0, 1, 2], none_for=(0, 1, 2))
    assert cross_validate(job, tmp_path) == {}
    assert job.calls == [0, 1, 2]
    assert not (tmp_path / "results.json").exists()
    assert not list(tmp_path.rglob("metrics.json"))
    # the next run on rank 0 trains every fold
    rank0 = FakeJob([0, 1, 2])
    assert cross_validate(rank0, tmp_path)["task"] == "fake"
    assert rank0.calls == [0, 1, 2]


def test_a_stale_results_file_is_not_rewritten_when_a_fold_is_missing(tmp_path):
    first = cross_validate(FakeJob([0, 1]), tmp_path)
    (tmp_path / "fold0" / "metrics.json").unlink()
    assert cross_validate(FakeJob([0, 1], none_for=(0,)), tmp_path) == {}
    assert json.loads((tmp_path / "results.json").read_text()) == first


def test_finished_metrics(tmp_path):
    assert finished_metrics(tmp_path / "fold0", "fold 0") is None
    (tmp_path / "fold0").mkdir()
    assert finished_metrics(tmp_path / "fold0", "fold 0") is None
    (tmp_path / "fold0" / "metrics.json").mkdir()  # not a file
    assert finished_metrics(tmp_path / "fold0", "fold 0") is None
    (tmp_path / "fold1").mkdir()
    (tmp_path / "fold1" / "metrics.json").write_text('{"a": 1}')
    assert finished_metrics(tmp_path / "fold1", "fold 1") == {"a": 1}


def test_summarize_mean_std_per_fold():
    per_fold = [{"a": 1.0, "b": 4, "c": 0.0}, {"a": 2.0, "b": 6}, {"a": 6.0, "b": 8, "c": 1.0}]
    out = summarize(per_fold, ["a", "b", "c", "absent"])
    assert set(out) == {"a", "b"}  # c is missing in one fold, absent in all
    assert out["a"]["mean"] == pytest.approx(3.0)
    assert out["a"]["std"] == pytest.approx(np.std([1.0, 2.0, 6.0]))  # ddof 0
    assert out["a"]["std"] != pytest.approx(np.std([1.0, 2.0, 6.0], ddof=1))
    assert out["a"]["per_fold"] == [1.0, 2.0, 6.0]
    assert out["b"] == {"mean": 6.0, "std": pytest.approx(np.sqrt(8 / 3)), "per_fold": [4.0, 6.0, 8.0]}
    for entry in out.values():
        assert type(entry["mean"]) is float and type(entry["std"]) is float
        assert all(type(v) is float for v in entry["per_fold"])
    json.dumps(out)  # plain JSON


def test_summarize_one_fold_and_key_order():
    out = summarize([{"x": 0.25, "y": 2}], ["y", "x"])
    assert list(out) == ["y", "x"]
    assert out["x"] == {"mean": 0.25, "std": 0.0, "per_fold": [0.25]}
