"""Composing the train config in-process, as ``python train.py ...`` does, for the tests of every family."""

from __future__ import annotations

from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

import mmnet.config  # noqa: F401  (registers the schemas)

CONF = Path(__file__).resolve().parents[1] / "conf"


def compose_train(overrides: list[str]) -> DictConfig:
    """The composed ``conf/train.yaml`` with ``overrides``."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="train", overrides=overrides)


def on_existing_data(task: str, root: Path, cache: Path) -> list[str]:
    """Overrides running ``task`` on the data at ``root`` (no generation), caching under ``cache``."""
    return [f"task={task}", f"data.root={root}", "data.generate=null", f"cache_dir={cache}", "progress=false"]
