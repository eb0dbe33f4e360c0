# Real sorting scenes in mmnet's scenes layout (see mmnet/data/scenes/layout.py):
# python train.py task=sort data=scenes data.root=/path/to/scenes
defaults:
  - /scenes_schema@_here_
  - _self_
name: scenes
layout: scenes
root: ???
on_bad: error
generate: null
features:
  image_size: [256, 192]
batch_size: 8
expressions_per_scene: 8
augment: true
num_workers: 2
pin_memory: true
