# Sweep jobs in parallel processes on this machine: python train.py -m hydra/launcher=parallel ...
# Each job trains with the cores it is given; n_jobs x torch threads should not exceed the machine's cores.
defaults:
  - joblib
n_jobs: 2
backend: loky
