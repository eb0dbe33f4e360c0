# @package _global_
# experiment=smoke for task=sort: 24 scenes, and a default contents model trained for one epoch on 3
# trials per bottle and action.
data:
  root: data/scenes_smoke
  generate:
    scenes: 24
task:
  contents_overrides: [task=contents, data=bottles_synth, data.root=data/bottles_smoke, data.generate.trials=3, model=bigru, action=all, target=content_fill, trainer.max_epochs=1]
