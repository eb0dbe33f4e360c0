# Synthetic bottle-contents clips, generated under data/ on first use (python -m mmnet.data.synth bottles).
defaults:
  - /bottles_schema@_here_
  - _self_
name: bottles_synth
layout: bottles
root: data/bottles_synth
on_bad: error
generate:
  seed: 0
  trials: 20
features:
  noise_threshold_db: null
batch_size: 32
num_workers: 0
pin_memory: false
