# Classify one recording with a trained checkpoint; the usage is hydra.help.header below (python predict.py --help).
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
  help:
    header: |
      predict.py: classify one recording with a trained checkpoint or run folder.

        python predict.py checkpoint=<run folder> recording=<...>/exec_<k>/<behavior> [top_k=5] [--json]
        python predict.py checkpoint=<run folder> ensemble=true recording=...    # every fold's model averaged
        python predict.py 'checkpoint=[<shake run>,<drop run>]' recording=<...>/exec_<k>   # behaviors combined
        python predict.py checkpoint=... recording=... stream=true               # estimates every 100 ms
    template: |  # no config groups: this command has none of its own (conf/ holds train.py's)
      ${hydra.help.header}
      == Config ==
      Override anything in the config (key=value)

      $CONFIG

      ${hydra.help.footer}
  run:
    dir: .
  output_subdir: null
