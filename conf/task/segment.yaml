# @package _global_
# Continuous sub-action segmentation of 'making cereal' (Pieropan et al., IROS 2014): HTK MFCC audio
# and object pose-pair features at 120 Hz, 6 sub-actions + garbage, subject-based folds.
# python train.py task=segment model=hmm | model=hmm_neural | model=ctc
defaults:
  - override /data: cereal_synth
  - override /model: hmm
  - override /cv: subject4
task:
  name: segment
  label: a${data.features.audio_coefficients}_${data.features.pose}
trainer:
  max_epochs: 20
optim:
  lr: 3e-3
  weight_decay: 1e-4
