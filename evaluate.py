"""Evaluate: ``python evaluate.py run_dir=DIR`` writes tables and figures of a run or sweep to DIR/report."""

import hydra
from omegaconf import DictConfig

from mmnet.report.job import evaluate  # also registers the evaluate schema


@hydra.main(version_base="1.3", config_path="conf", config_name="evaluate")
def main(cfg: DictConfig) -> None:
    evaluate(cfg)


if __name__ == "__main__":
    main()
