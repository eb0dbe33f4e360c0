# Synthetic CY101, generated under data/ on first use (python -m mmnet.data.synth explore).
defaults:
  - /exploration_schema@_here_
  - _self_
name: cy101_synth
layout: cy101
root: data/cy101_synth
on_bad: error        # invalid content is an error; `skip` leaves those recordings out and lists them
generate:
  seed: 0
  objects_per_category: 5
  trials: 5
  categories: null   # null = the 20 CY101 categories
batch_size: 5
num_workers: 0
pin_memory: false
