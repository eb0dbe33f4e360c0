"""The sorting job end to end on tiny data: scenes whose bottles hold what a tiny contents run knows,
grounding, episodes, their logs, the report; and its bad input."""

from __future__ import annotations

import json
import shutil

import pytest
import torch
from omegaconf import OmegaConf

import mmnet.config  # noqa: F401
from mmnet.data.problems import DatasetError
from mmnet.data.scenes.instructions import scene_instructions, write_instructions
from mmnet.data.scenes.layout import load_scenes, read_scenes
from mmnet.evaluate import evaluate
from mmnet.run import train
from mmnet.tasks.sort.episodes import replay
from tests.configs import compose_train, on_existing_data

KNOWN = (("pill", "1/4"), ("tablet", "3/4"), ("pill", "2/4"), ("empty", "0"))
"""What the tiny contents run (`bottles_runs_root`: empty, pill, tablet) has recordings of."""

TINY_MODEL = [
    "model.widths=[8,16,16,32,32]",
    "model.blocks=[1,1,1,1]",
    "model.fusion=[32,32,16]",
    "model.head=32",
    "model.text_hidden=16",
    "trainer.max_epochs=1",
    "progress=false",
]


@pytest.fixture(scope="module")
def contents_run(bottles_runs_root, tmp_path_factory):
    """A finished one-epoch content x fill run on the tiny bottles."""
    run_dir = tmp_path_factory.mktemp("contents") / "run"
    overrides = ["model.hidden=8", "model.layers=1", "action=all", "target=content_fill"]
    cfg = compose_train(
        [*on_existing_data("contents", bottles_runs_root, run_dir.parent / "cache"), *overrides]
    )
    cfg.trainer.max_epochs, cfg.progress = 1, False
    train(cfg, run_dir)
    (run_dir / ".hydra").mkdir()
    (run_dir / ".hydra" / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    return run_dir


def _rebottled(scenes_root, root, contents=KNOWN):
    """A copy of the tiny scenes whose bottles hold ``contents`` in turn (they look the same whatever they
    hold, so the images stay right), with the instructions made anew."""
    shutil.copytree(scenes_root, root)
    scenes, _ = read_scenes(root)
    turn = 0
    for scene in scenes:
        path = root / "scenes" / f"{scene.id}.json"
        record = json.loads(path.read_text())
        for o in record["objects"]:
            if o["kind"] == "bottle":
                o["content"], o["fill"] = contents[turn % len(contents)]
                turn += 1
        path.write_text(json.dumps(record))
    scenes, _ = read_scenes(root)
    write_instructions(root / "instructions.jsonl", [i for s in scenes for i in scene_instructions(s)])
    return root


def _cfg(root, cache, contents_run, overrides=()):
    base = on_existing_data("sort", root, cache)
    return compose_train(
        [
            *base,
            f"task.contents_run={contents_run}",
            "data.features.image_size=[128,96]",
            *TINY_MODEL,
            *overrides,
        ]
    )


def test_sort_run_grounds_listens_logs_and_reports(scenes_root, contents_run, tmp_path):
    root = _rebottled(scenes_root, tmp_path / "scenes")
    run_dir = tmp_path / "sweep" / "run"
    results = train(_cfg(root, tmp_path / "cache", contents_run), run_dir)
    assert results["task"] == "sort" and 0.0 <= results["grounding"]["object"] <= 1.0
    summary = json.loads((run_dir / "data.json").read_text())
    assert (
        summary["instructions"]
        == results["train_instructions"] + results["val_instructions"] + results["test_instructions"]
    )
    assert results["train_scenes"] + results["val_scenes"] + results["test_scenes"] == summary["scenes"]
    scenes, instructions, _ = load_scenes(root)
    by_scene = {s.id: s for s in scenes}
    logs = [json.loads(line) for line in (run_dir / "fold0" / "episodes.jsonl").read_text().splitlines()]
    assert {e["strategy"] for e in logs} == {"vision", "all", "early"}
    assert len(logs) == 3 * results["test_instructions"]
    for log in logs:
        assert replay(log, by_scene[log["scene"]], instructions[log["instruction"]]) == log["success"]
        if log["strategy"] == "all" and log["sound"]:
            assert log["manipulations"] == len(log["heard"]) >= 1
    grounded = torch.load(run_dir / "fold0" / "grounding.pt", weights_only=False)
    assert set(grounded) == {"val", "test"}
    written = evaluate(OmegaConf.create({"run_dir": str(tmp_path / "sweep"), "ablation": False}))
    assert written["sort_table_run.md"].is_file() and written["sort_scenes_run.png"].is_file()


def test_a_bottle_the_contents_run_does_not_know_names_its_scene(scenes_root, contents_run, tmp_path):
    root = _rebottled(scenes_root, tmp_path / "scenes", contents=(("capsule", "1/4"),))
    with pytest.raises(DatasetError, match=r"scene_\d{4}\.json.*capsule 1/4"):
        train(_cfg(root, tmp_path / "cache", contents_run), tmp_path / "run")
    assert not (tmp_path / "run" / "fold0").exists() and not (tmp_path / "run" / "data.json").exists()


def test_a_contents_run_that_is_not_one_is_refused(scenes_root, tmp_path):
    root = _rebottled(scenes_root, tmp_path / "scenes")
    other = tmp_path / "other"
    other.mkdir()
    (other / "results.json").write_text(json.dumps({"task": "categorize"}))
    with pytest.raises(DatasetError, match=r"other.*task=contents run.*found a task=categorize run"):
        train(_cfg(root, tmp_path / "cache", other), tmp_path / "run")
    with pytest.raises(DatasetError, match=r"found no results.json"):
        train(_cfg(root, tmp_path / "cache", tmp_path / "nowhere"), tmp_path / "run")
