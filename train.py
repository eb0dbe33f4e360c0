"""Train: ``python train.py behavior=shake`` (see ``python train.py --help`` for the groups)."""

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import mmnet.config  # noqa: F401  (registers the schemas)
from mmnet.cli import reported_errors


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    """Returns the run's objective for a hyper-parameter sweeper (`mmnet.run.objective`)."""
    # imported here, not above, so that --help and a mistyped override answer before torch and Lightning load
    from mmnet.run import objective, train

    with reported_errors():
        return objective(train(cfg, HydraConfig.get().runtime.output_dir))


if __name__ == "__main__":
    main()
