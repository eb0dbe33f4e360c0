"""Tiny synthetic sorting scenes, generated once per test session."""

from __future__ import annotations

from pathlib import Path

import pytest

from mmnet.data.scenes.synth.generate import SceneSettings, generate
from tests.shared import generated_once

TINY_SCENES = SceneSettings(seed=0, scenes=10)
"""10 scenes with their instructions: about 1 s to generate."""


@pytest.fixture(scope="session")
def scenes_root(tmp_path_factory) -> Path:
    """The `TINY_SCENES` root. Do not modify: copy it first."""
    return generated_once(
        tmp_path_factory, "scenes/scenes", lambda root: generate(root, TINY_SCENES, workers=1, progress=False)
    )
