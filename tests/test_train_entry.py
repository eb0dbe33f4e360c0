"""The train entry point: Hydra composition, schema checks, and the data preparation it runs today."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException

import mmnet.config  # noqa: F401
from mmnet.run import train

from .conftest import TINY

CONF = str(Path(__file__).resolve().parents[1] / "conf")


def _cfg(overrides):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(config_name="train", overrides=overrides)


def _tiny_overrides(root, cache):
    return [
        f"data.root={root}",
        f"cache_dir={cache}",
        "workers=1",
        "progress=false",
        f"data.generate.trials={TINY.trials}",
        f"data.generate.categories=[{','.join(TINY.categories)}]",
    ]


def test_train_prepares_data_and_writes_the_summary(tiny_root, tmp_path):
    cfg = _cfg([*_tiny_overrides(tiny_root, tmp_path / "cache"), "behavior=hold"])
    info = train(cfg, tmp_path / "run")
    assert info["recordings"] == 15 and info["categories"] == 3
    assert [f["test"] for f in info["folds"]] == [3] * 5
    assert json.loads((tmp_path / "run" / "data_summary.json").read_text())["behavior"] == "hold"
    assert json.loads((tmp_path / "run" / "skipped.json").read_text()) == []


def test_train_generates_missing_synthetic_data(tmp_path):
    root = tmp_path / "fresh"
    cfg = _cfg(
        [*_tiny_overrides(root, tmp_path / "cache"), "behavior=look", "data.generate.objects_per_category=5"]
    )
    info = train(cfg)
    assert info["shapes"] == {"vision": [2, 3, 90, 120]}
    assert (root / "synth_manifest.json").is_file()


def test_folds_subset_and_unknown_fold(tiny_root, tmp_path):
    overrides = [*_tiny_overrides(tiny_root, tmp_path / "cache"), "behavior=hold"]
    assert [f["fold"] for f in train(_cfg([*overrides, "cv.folds=[2]"]))["folds"]] == [2]
    with pytest.raises(ValueError, match="folds \\[7\\] do not exist"):
        train(_cfg([*overrides, "cv.folds=[7]"]))


def test_misspelt_key_fails_naming_it():
    with pytest.raises(ConfigCompositionException) as error:
        _cfg(["data.roott=/x"])
    assert "roott" in str(error.value.__cause__ or error.value)


def test_every_behavior_config_matches_the_behavior_table():
    from mmnet.data.behaviors import BEHAVIORS

    for name, b in BEHAVIORS.items():
        cfg = _cfg([f"behavior={name}"])
        assert (cfg.behavior.name, cfg.behavior.folder) == (b.name, b.folder)


def test_help_lists_the_groups():
    out = subprocess.run(
        [sys.executable, "train.py", "--help"],
        cwd=Path(CONF).parent,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    for group in ("behavior:", "data:", "cv:", "task:"):
        assert group in out
