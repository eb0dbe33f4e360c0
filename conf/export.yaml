# Export a categorization checkpoint: python export.py checkpoint=.../fold0/checkpoints/best.ckpt format=onnx|torchscript [out=FILE]
defaults:
  - export_schema
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

checkpoint: ???   # a fold's checkpoint file
format: onnx      # onnx or torchscript
out: null         # null: beside the checkpoint (best.onnx, best.pt)

hydra:
  run:
    dir: .
  output_subdir: null
