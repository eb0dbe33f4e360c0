"""The contents job end to end on tiny synthetic bottle data: both models, both targets, the report."""

from __future__ import annotations

import json

import pytest
import torch
from omegaconf import OmegaConf

import mmnet.config  # noqa: F401
from mmnet.evaluate import evaluate
from mmnet.run import train
from tests.configs import compose_train, on_existing_data

FAST = ["trainer.max_epochs=1", "progress=false"]


def _cfg(root, cache, overrides):
    return compose_train([*on_existing_data("contents", root, cache), *FAST, *overrides])


@pytest.mark.parametrize(
    ("overrides", "n_classes", "examples_per_test_clip"),
    [
        (["model=bigru", "model.hidden=8", "model.layers=1", "action=shake"], 12, 5),
        (["model=vggish", "model.width=0.0625", "action=all", "target=content_fill"], 34, 5 / 4),
    ],
)
def test_contents_run_trains_selects_and_reports(
    bottles_runs_root, tmp_path, overrides, n_classes, examples_per_test_clip
):
    results = train(_cfg(bottles_runs_root, tmp_path / "cache", overrides), tmp_path / "sweep" / "run")
    assert len(results["classes"]) == n_classes and 0.0 <= results["accuracy"]["mean"] <= 1.0
    split = json.loads((tmp_path / "sweep" / "run" / "fold0" / "metrics.json").read_text())
    assert set(split["per_content"]) == {"empty", "pill", "tablet"}
    predictions = torch.load(tmp_path / "sweep" / "run" / "fold0" / "predictions.pt", weights_only=True)
    assert predictions["probs"].shape == (split["examples"], n_classes)
    test_clips = split["test_clips"] if "action=all" in overrides else split["test_clips"] / 4
    assert split["examples"] == pytest.approx(test_clips * examples_per_test_clip)
    assert (tmp_path / "sweep" / "run" / "fold0" / "checkpoints" / "best.ckpt").is_file()
    written = evaluate(OmegaConf.create({"run_dir": str(tmp_path / "sweep"), "ablation": False}))
    table = "contents_table.md" if "target=content_fill" not in overrides else "content_fill_table.md"
    assert written[table].is_file()


def test_too_few_trials_say_the_minimum_and_how_to_get_it(tmp_path):
    from mmnet.data.bottles.synth.generate import BottleSettings, generate

    root = tmp_path / "bottles"
    generate(
        root,
        BottleSettings(trials=2, contents=("pill", "tablet"), actions=("yaw",)),
        workers=1,
        progress=False,
    )
    with pytest.raises(ValueError, match=r"at least 3 trials.*has 2; .*--trials 3"):
        train(_cfg(root, tmp_path / "cache", ["action=yaw"]), tmp_path / "run")
    assert (tmp_path / "run" / "skipped.json").is_file()
