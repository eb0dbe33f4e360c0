# @package _global_
# The published hyper-parameters (Tatiya & Sinapov 2019 and its public code): the paper's TT-GRU
# (input [2, 90, 90, 2], hidden 1296 = [6, 6, 6, 6], ranks 4), Adam lr 1e-4, batch 5; early stopping on
# the validation objects (the public code had no validation split and reported its best test epoch).
defaults:
  - override /model/vision: ttgru_paper
optim:
  lr: 1e-4
data:
  batch_size: 5
trainer:
  max_epochs: 100
callbacks:
  early_stopping:
    enabled: true
    patience: 15
