# @package _global_
# Bottle contents from manipulation sounds (Robotics and Autonomous Systems, sections 5.2 and 7.1):
# visually identical bottles, 12 contents x 3 fill levels, 4 actions; MFCC + Bi-GRU or VGGish.
# python train.py task=contents model=bigru action=all target=content | target=content_fill
defaults:
  - override /data: bottles_synth
  - override /model: bigru
  - override /cv: per_class
  - override /action: all
task:
  name: contents
  label: ${action.name}_${target}
trainer:
  max_epochs: 10        # all-actions Bi-GRU: 7.5 min on a 2-core CPU; the best validation epoch is kept
optim:
  lr: 1e-3
  weight_decay: 1e-4
