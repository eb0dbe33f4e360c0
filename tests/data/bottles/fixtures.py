"""Tiny synthetic bottle clips, generated once per test session."""

from __future__ import annotations

from pathlib import Path

import pytest

from mmnet.data.bottles.synth.generate import BottleSettings, generate
from tests.shared import generated_once


@pytest.fixture(scope="session")
def bottles_runs_root(tmp_path_factory) -> Path:
    """Synthetic bottle clips for the contents runs: 3 contents x their fills x 4 actions x 6 trials."""
    settings = BottleSettings(seed=0, trials=6, contents=("empty", "pill", "tablet"))
    return generated_once(
        tmp_path_factory,
        "bottles_runs/bottles",
        lambda root: generate(root, settings, workers=1, progress=False),
    )
