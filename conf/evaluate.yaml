# Report on a finished run or sweep: python evaluate.py [run_dir=outputs/categorize/.../<date_time>]
defaults:
  - evaluate_schema
  - override hydra/job_logging: console   # the log goes to <run_dir>/report/evaluate.log (mmnet.evaluate)
  - _self_

run_dir: null       # a run folder (with results.json) or a sweep holding many; null: the run or sweep
                    # whose results.json was written last under outputs/ and multirun/
ablation: true      # multimodal runs: accuracy with each modality removed (needs checkpoints and data)
eval:
  example: null     # OBJECT/EXEC whose category estimates over time are plotted (Fig. 7); null: the first

hydra:
  help:
    header: |
      evaluate.py: tables and figures of a finished run or sweep, written to <run_dir>/report/.

        python evaluate.py                        # the run or sweep whose results were written last
        python evaluate.py run_dir=outputs/categorize/cy101_synth/fusion/shake/<date_time>
        python evaluate.py run_dir=multirun/categorize/cy101_synth/<date_time> ablation=false
    template: |  # no config groups: this command has none of its own (conf/ holds train.py's)
      ${hydra.help.header}
      == Config ==
      Override anything in the config (key=value)

      $CONFIG

      ${hydra.help.footer}
  run:
    dir: .                   # Hydra writes nothing itself: no outputs/ folder, nothing under a mistyped run_dir
  output_subdir: null
