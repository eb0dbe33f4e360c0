# Classify one recording with a trained checkpoint:
#   python predict.py checkpoint=outputs/categorize/.../fold0/checkpoints/best.ckpt recording=data/cy101_synth/rc_data/<object>/trial_1/exec_1/shake [top_k=5] [--json]
#   python predict.py checkpoint=<run folder> [ensemble=true] recording=...          # best fold, or all folds averaged
#   python predict.py 'checkpoint=[<shake run>,<drop run>]' recording=.../exec_1      # behaviors combined
#   python predict.py checkpoint=... recording=... stream=true                       # anytime estimates every 100 ms
defaults:
  - predict_schema
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

checkpoint: ???      # a checkpoint file, a run folder, or a list of them (one per behavior)
recording: ???       # a CY101 execution folder (.../exec_<k>/<behavior>), or .../exec_<k> (needed for several behaviors)
top_k: 5
ensemble: false      # a run folder: the mean of every fold's best checkpoint instead of the best fold's
allow_missing: false # predict without a modality the recording lacks (models trained with modality dropout)
json: false          # print JSON instead of a table (also: --json)
device: cpu
stream: false        # replay the recording as it was recorded and print the estimate after each update
update_s: 0.1        # stream: seconds of the recording per update
realtime: true       # stream: wait for each update's moment (false: as fast as the updates run)
duration_s: null     # stream: the interaction's expected length (null: the model's frame count at 10 fps)
known_length: false  # stream: lay the grid over the recording's own lengths (the offline truncation's estimates)

hydra:
  run:
    dir: .
  output_subdir: null
