"""Predict: ``python predict.py checkpoint=PATH recording=DIR [top_k=5] [--json]`` classifies one recording.

``checkpoint`` is a fold's checkpoint file or a run folder (its best fold, or ``ensemble=true`` for every
fold); a list of them, one per behavior, combines several behaviors of one object (``recording`` then names
the execution folder holding their behavior folders). See `mmnet.predict`.
"""

import sys

import hydra
from omegaconf import DictConfig

import mmnet.config  # noqa: F401  (registers the schemas)
from mmnet.cli import reported_errors


@hydra.main(version_base="1.3", config_path="conf", config_name="predict")
def main(cfg: DictConfig) -> None:
    # imported here, not above, so that --help and a mistyped override answer before torch and Lightning load
    from mmnet.predict import predict_from_config

    with reported_errors(ValueError):
        predict_from_config(cfg)


if __name__ == "__main__":
    sys.argv = ["json=true" if arg == "--json" else arg for arg in sys.argv]
    main()
