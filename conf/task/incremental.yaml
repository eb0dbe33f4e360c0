# @package _global_
# Class-incremental categorization (paper 002's future work): 15 categories first, the other 5 added one
# at a time, never retraining from scratch (mmnet/tasks/categorize/incremental.py).
# python train.py experiment=incremental   (or task=incremental on any behavior)
task:
  name: incremental
  label: ${behavior.name}
  incremental:
    base: 15              # categories of the first training
    order_seed: 0         # which categories come later: a seeded draw, the same on every fold
    epochs: 5             # fine-tuning epochs per added category
    memory: 60            # old training examples rehearsed by the iCaRL-style method, at most
    distill_weight: 1.0
    distill_temperature: 2.0
