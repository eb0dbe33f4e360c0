# Sweep jobs on a SLURM cluster through submitit: python train.py -m hydra/launcher=slurm hydra.launcher.partition=gpu ...
defaults:
  - submitit_slurm
timeout_min: 120
cpus_per_task: 8
gpus_per_node: 1
tasks_per_node: 1
mem_gb: 32
nodes: 1
