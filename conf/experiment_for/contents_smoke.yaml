# @package _global_
# experiment=smoke for task=contents: 3 trials per bottle and action (the set task=sort's smoke
# trains its contents model on).
data:
  root: data/bottles_smoke
  generate:
    trials: 3
