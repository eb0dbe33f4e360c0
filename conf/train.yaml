# Main job: object categorization on exploration data (paper 002).
defaults:
  - train_schema
  - data: cy101_synth
  - behavior: shake
  - model: fusion
  - cv: object5
  - optim: adam
  - trainer: default
  - callbacks: default
  - action: null        # bottle data only (task=contents picks all)
  - task: categorize   # after the groups it may override (task=segment picks cereal data and HMMs)
  - _self_
  - experiment: null
  - optional experiment_for@_global_: ${task}_${experiment}   # an experiment's part for one task family
  - hparams_search: null   # fusion_optuna: python train.py -m hparams_search=fusion_optuna

seed: 0
cache_dir: .cache/features   # preprocessed features, reused across runs
workers: 0                   # processes for generation and features; 0 = one per core
threads: null                # torch threads of each process; null: its share of the cores (parallel sweep jobs, parallel folds)
parallel_folds: null         # folds trained at once, one torch thread each; null: on a CPU as many as finish soonest on its cores (5 folds, 2 cores: 3 then 2), one at a time beside another job; 1 on a GPU
progress: true
output_dir: ${hydra:runtime.output_dir}
eval:
  time_steps: 10             # test predictions also at 10%, 20%, ... 100% of the interaction

hydra:
  help:
    header: |
      train.py: train and test a model under cross-validation. A run writes its checkpoints, TensorBoard logs,
      predictions and results.json to outputs/<task>/<data>/<model>/<behavior>/<date_time>/.

        python train.py model=fusion behavior=shake       # the main job (make train)
        python train.py experiment=smoke                  # the whole path in seconds on a small set, any task
        python train.py task=segment                      # another family: segment, contents, sort, incremental
        python train.py -m model=vision,audio,haptic,fusion 'behavior=glob(*)'   # the paper's Table I
        python train.py -m hparams_search=fusion_optuna   # tuning on the validation objects, resumable
        python evaluate.py run_dir=<run or sweep folder>  # its tables and figures

      experiment_for is not set by hand: experiment picks its part for the task family.
  run:
    dir: outputs/${task.name}/${data.name}/${model.name}/${task.label}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${task.name}/${data.name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:job.num}_${model.name}_${task.label}
