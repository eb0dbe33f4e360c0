# @package _global_
# experiment=smoke for task=segment: 4 subjects (one a fold-group) x 2 recordings.
data:
  root: data/cereal_smoke
  generate:
    subjects: 4
    recordings_per_subject: 2
