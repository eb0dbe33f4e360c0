"""Evaluate: ``python evaluate.py run_dir=DIR`` writes tables and figures of a run or sweep to DIR/report."""

import hydra
from omegaconf import DictConfig

import mmnet.config  # noqa: F401  (registers the schemas)
from mmnet.cli import reported_errors


@hydra.main(version_base="1.3", config_path="conf", config_name="evaluate")
def main(cfg: DictConfig) -> None:
    # imported here, not above, so that --help and a mistyped override answer before torch and Lightning load
    from mmnet.evaluate import evaluate

    with reported_errors():
        evaluate(cfg)


if __name__ == "__main__":
    main()
