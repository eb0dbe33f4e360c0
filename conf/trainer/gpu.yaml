# @package _global_
# One GPU: bfloat16 mixed precision, and the datamodule's loading in worker processes into pinned
# memory. python train.py trainer=gpu [experiment=paper]
defaults:
  - default@trainer
trainer:
  accelerator: gpu
  devices: 1
  precision: bf16-mixed
data:
  pin_memory: true
  num_workers: 4
