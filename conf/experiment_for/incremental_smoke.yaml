# @package _global_
# experiment=smoke for task=incremental: categorize's small set (1 execution per object), one
# fine-tuning epoch per added category.
data:
  root: data/cy101_smoke
  generate:
    trials: 1
task:
  incremental:
    epochs: 1
