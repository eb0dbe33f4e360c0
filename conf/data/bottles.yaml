# Real bottle-contents clips in mmnet's bottles layout (see mmnet/data/bottles/layout.py):
# python train.py task=contents data=bottles data.root=/path/to/bottles
defaults:
  - /bottles_schema@_here_
  - _self_
name: bottles
layout: bottles
root: ???
on_bad: error
generate: null
batch_size: 32
num_workers: 2
pin_memory: true
