"""Evaluate: ``python evaluate.py run_dir=DIR`` writes tables and figures of a run or sweep to DIR/report."""

import hydra
from omegaconf import DictConfig

import mmnet.config  # noqa: F401  (registers the schemas)
from mmnet.evaluate import evaluate
from mmnet.run import reported_errors


@hydra.main(version_base="1.3", config_path="conf", config_name="evaluate")
def main(cfg: DictConfig) -> None:
    with reported_errors():
        evaluate(cfg)


if __name__ == "__main__":
    main()
