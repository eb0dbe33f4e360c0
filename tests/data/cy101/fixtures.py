"""Tiny synthetic CY101 roots, generated once per test session."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from mmnet.data.cy101.behaviors import behavior
from mmnet.data.cy101.synth.generate import ExploreSettings, generate
from tests.shared import generated_once

TINY = ExploreSettings(seed=0, objects_per_category=5, trials=1, categories=("ball", "can", "cup"))
TINY_BEHAVIORS = ("hold", "tap", "look")


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory) -> Path:
    """A generated CY101 root (3 categories x 5 objects x 1 execution; hold, tap, look). Do not modify."""
    return generated_once(
        tmp_path_factory,
        "cy101/root",
        lambda root: generate(root, TINY, [behavior(b) for b in TINY_BEHAVIORS], workers=1, progress=False),
    )


@pytest.fixture
def tiny_copy(tiny_root, tmp_path) -> Path:
    """A private copy of the tiny root, for tests that damage files."""
    copy = tmp_path / "root"
    shutil.copytree(tiny_root, copy)
    return copy
