# Main job: object categorization on exploration data (paper 002).
defaults:
  - train_schema
  - task: categorize
  - data: cy101_synth
  - behavior: shake
  - cv: object5
  - _self_

seed: 0
cache_dir: .cache/features   # preprocessed features, reused across runs
workers: 0                   # processes for generation and features; 0 = one per core
progress: true

hydra:
  run:
    dir: outputs/${task.name}/${data.name}/${behavior.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${task.name}/${data.name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:job.num}_${behavior.name}
