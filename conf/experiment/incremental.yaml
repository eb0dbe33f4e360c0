# @package _global_
# Class-incremental categorization on drop, where the fusion network is strongest of the short
# behaviors (71.0% in Table I) and a fold trains in a third of shake's time.
defaults:
  - override /task: incremental
  - override /behavior: drop
