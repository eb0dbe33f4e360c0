# @package _global_
# Sorting from instructions (audio-visual robotic sorting, Secs. 3-7): ground "Place the bottle with
# capsule in the left bowl" on a tabletop scene, listen to the bottles vision cannot tell apart.
# python train.py task=sort [task.contents_run=DIR]
defaults:
  - override /data: scenes_synth
  - override /model: grounding
  - override /cv: scenes
task:
  name: sort
  label: grounding
  contents_run: null        # a finished task=contents run; null: train the one below first, into <run>/contents
  contents_overrides: [task=contents, data=bottles_synth, model=bigru, action=all, target=content_fill, trainer.max_epochs=4]
  stop_tolerance: 0.01      # early stopping may lose at most 1 point of validation success
trainer:
  max_epochs: 30
  # bf16-mixed on a GPU or a CPU with bfloat16 units (about twice the float32 speed with AMX / AVX-512
  # BF16), 32-true on a CPU without them (where bfloat16 is several times slower)
  precision: ${mixed_where_fast:bf16-mixed,${trainer.accelerator}}
optim:
  lr: 1e-3
  weight_decay: 1e-4
