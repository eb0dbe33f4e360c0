# Adam. The paper used lr 1e-4 with batch 5 (experiment=paper); 1e-3 lets the CPU main job converge
# in its few epochs. weight_decay is the L2 penalty that the paper's public code forgot to add.
lr: 1e-3
weight_decay: 1e-4
label_smoothing: 0.0
