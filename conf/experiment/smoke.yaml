# @package _global_
# A one-minute end-to-end check: a small synthetic set (1 execution per object), the short hold
# behavior, fold 0, two epochs.
defaults:
  - override /behavior: hold
data:
  root: data/cy101_smoke
  generate:
    trials: 1
cv:
  folds: [0]
trainer:
  max_epochs: 2
