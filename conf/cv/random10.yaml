# The cereal paper's protocol: 10 random train/test splits of the recordings, results averaged.
# Subjects mix across splits (the paper's choice); a validation part of each training split selects.
kind: random
repeats: 10
test_fraction: 0.25
val_fraction: 0.2
seed: 0
folds: null
