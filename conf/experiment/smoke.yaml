# @package _global_
# A one-minute end-to-end check of any task family: fold 0, two epochs, the short hold behavior (where
# the family has behaviors), and the family's small synthetic set (conf/experiment_for/<task>_smoke.yaml:
# categorize and incremental take 1 execution per object; segment 4 subjects x 2 recordings; contents 3
# trials per bottle and action; sort 24 scenes and that small bottle set).
defaults:
  - override /behavior: hold
cv:
  folds: [0]
trainer:
  max_epochs: 2
