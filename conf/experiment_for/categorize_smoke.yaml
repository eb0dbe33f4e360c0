# @package _global_
# experiment=smoke for task=categorize: a small synthetic set (1 execution per object).
data:
  root: data/cy101_smoke
  generate:
    trials: 1
