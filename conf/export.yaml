# Export a categorization checkpoint; the usage is hydra.help.header below (python export.py --help).
defaults:
  - export_schema
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

checkpoint: ???   # a fold's checkpoint file
format: onnx      # onnx or torchscript
out: null         # null: beside the checkpoint (best.onnx, best.pt)

hydra:
  help:
    header: |
      export.py: write a categorization checkpoint as a model file that runs without mmnet.

        python export.py checkpoint=<run>/fold0/checkpoints/best.ckpt format=onnx|torchscript [out=FILE]
    template: |  # no config groups: this command has none of its own (conf/ holds train.py's)
      ${hydra.help.header}
      == Config ==
      Override anything in the config (key=value)

      $CONFIG

      ${hydra.help.footer}
  run:
    dir: .
  output_subdir: null
