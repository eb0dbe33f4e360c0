# Synthetic 'making cereal' recordings, generated under data/ on first use
# (python -m mmnet.data.synth cereal): 8 subjects, each with their own style.
defaults:
  - /cereal_schema@_here_
  - _self_
name: cereal_synth
layout: cereal
root: data/cereal_synth
on_bad: error        # invalid content is an error; `skip` leaves those recordings out and lists them
generate:
  seed: 0
  subjects: 8
  recordings_per_subject: 6
features:
  audio_coefficients: 5   # the paper's a[1..5]
  pose: d                 # d | d+theta | d+d_theta | d+theta+d_theta
  channel: 0
batch_size: 4
num_workers: 0
pin_memory: false
