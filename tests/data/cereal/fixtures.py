"""Tiny synthetic cereal recordings, generated once per test session."""

from __future__ import annotations

from pathlib import Path

import pytest

from mmnet.data.cereal.synth.generate import CerealSettings, generate
from tests.shared import generated_once

CEREAL_TINY = CerealSettings(seed=0, subjects=3, recordings_per_subject=2)


@pytest.fixture(scope="session")
def cereal_runs_root(tmp_path_factory) -> Path:
    """Synthetic cereal recordings for the segmentation runs: 3 subjects x 2 recordings (about 15 s)."""
    return generated_once(
        tmp_path_factory,
        "cereal_runs/cereal",
        lambda root: generate(root, CEREAL_TINY, workers=1, progress=False),
    )
