# @package _global_
# Hyper-parameter search on the validation objects' accuracy (results.json's val_accuracy; the test
# objects are never scored for it): python train.py -m hparams_search=fusion_optuna [behavior=drop]
# [hydra.sweeper.n_trials=20]. The study is stored beside the trials; the same command run again resumes
# it (hydra_plugins/mmnet_sweepers: an interrupted trial reruns in its folder, finished folds reused).
# Each trial's folder is named by a digest of its overrides (.hydra/overrides.yaml lists them).
defaults:
  - override /hydra/sweeper: mmnet_optuna

hydra:
  sweep:
    dir: multirun/search/${model.name}_${behavior.name}
    subdir: trial_${digest:${hydra.job.override_dirname}}   # named by its parameters
  sweeper:
    direction: maximize
    study_name: ${model.name}_${behavior.name}
    storage: sqlite:///${hydra.sweep.dir}/study.db
    n_trials: 20
    n_jobs: 1
    sampler:
      seed: 0
    params:
      optim.lr: tag(log, interval(1e-4, 1e-2))
      optim.weight_decay: tag(log, interval(1e-6, 1e-2))
      model.vision.dropout: interval(0.0, 0.5)
      model.audio.dropout: interval(0.0, 0.5)
      model.haptic.dropout: interval(0.0, 0.5)
