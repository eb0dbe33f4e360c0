# Adam (the paper: lr 1e-4, batch 5). weight_decay is the L2 penalty the public code forgot to add.
lr: 1e-4
weight_decay: 1e-4
label_smoothing: 0.0
