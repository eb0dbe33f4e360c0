# lightning.Trainer for each fold (CPU or one GPU: accelerator auto)
max_epochs: 5            # what the main job affords on a 2-core CPU; experiment=paper trains longer
accelerator: auto
devices: 1
strategy: auto
precision: 32-true
deterministic: true
gradient_clip_val: null
log_every_n_steps: 10
limit_train_batches: 1.0
