"""Shared fixtures: tiny synthetic CY101 and cereal roots generated once per test session."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from mmnet.data.behaviors import behavior
from mmnet.data.synth.cereal import CerealSettings
from mmnet.data.synth.cereal import generate as generate_cereal
from mmnet.data.synth.explore import ExploreSettings, generate

TINY = ExploreSettings(seed=0, objects_per_category=5, trials=1, categories=("ball", "can", "cup"))
TINY_BEHAVIORS = ("hold", "tap", "look")


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory) -> Path:
    """A generated CY101 root (3 categories x 5 objects x 1 execution; hold, tap, look). Do not modify."""
    root = tmp_path_factory.mktemp("cy101") / "root"
    generate(root, TINY, [behavior(b) for b in TINY_BEHAVIORS], workers=1, progress=False)
    return root


@pytest.fixture
def tiny_copy(tiny_root, tmp_path) -> Path:
    """A private copy of the tiny root, for tests that damage files."""
    copy = tmp_path / "root"
    shutil.copytree(tiny_root, copy)
    return copy


CEREAL_TINY = CerealSettings(seed=0, subjects=3, recordings_per_subject=2)


@pytest.fixture(scope="session")
def cereal_runs_root(tmp_path_factory) -> Path:
    """Synthetic cereal recordings for the segmentation runs: 3 subjects x 2 recordings (about 15 s)."""
    root = tmp_path_factory.mktemp("cereal_runs") / "cereal"
    generate_cereal(root, CEREAL_TINY, workers=1, progress=False)
    return root


@pytest.fixture(scope="session")
def bottles_runs_root(tmp_path_factory) -> Path:
    """Synthetic bottle clips for the contents runs: 3 contents x their fills x 4 actions x 6 trials."""
    from mmnet.data.synth.bottles import BottleSettings
    from mmnet.data.synth.bottles import generate as generate_bottles

    root = tmp_path_factory.mktemp("bottles_runs") / "bottles"
    generate_bottles(
        root,
        BottleSettings(seed=0, trials=6, contents=("empty", "pill", "tablet")),
        workers=1,
        progress=False,
    )
    return root
