"""Export: ``python export.py checkpoint=PATH format=onnx|torchscript [out=FILE]`` writes a model file that
runs without mmnet (see `mmnet.export`)."""

import hydra
from omegaconf import DictConfig

import mmnet.config  # noqa: F401  (registers the schemas)
from mmnet.cli import reported_errors


@hydra.main(version_base="1.3", config_path="conf", config_name="export")
def main(cfg: DictConfig) -> None:
    # imported here, not above, so that --help and a mistyped override answer before torch and Lightning load
    from mmnet.export import export_from_config

    with reported_errors(ValueError):
        export_from_config(cfg)


if __name__ == "__main__":
    main()
