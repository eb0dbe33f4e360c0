# The real CY101 recordings: python train.py data=cy101 data.root=/path/to/CY101
defaults:
  - /exploration_schema@_here_
  - _self_
name: cy101
layout: cy101
root: ???
on_bad: error
generate: null
batch_size: 5
num_workers: 2
pin_memory: true
