# Real 'making cereal' recordings in mmnet's cereal layout (see mmnet/data/cereal/layout.py):
# python train.py task=segment data=cereal data.root=/path/to/cereal
defaults:
  - /cereal_schema@_here_
  - _self_
name: cereal
layout: cereal
root: ???
on_bad: error
generate: null
labels: all        # all: 6 sub-actions + garbage; pour: the paper's Table III (pour milk, pour cereals, garbage)
features:
  audio_coefficients: 5
  pose: d
  channel: 0
batch_size: 4
num_workers: 2
pin_memory: true
