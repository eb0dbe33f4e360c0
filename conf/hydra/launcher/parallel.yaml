# Sweep jobs in parallel processes on this machine: python train.py -m hydra/launcher=parallel ...
# Each job gets an equal share of the cores as torch threads (`threads: null`; set `threads` to override).
defaults:
  - joblib
n_jobs: 2
backend: loky
