# One random split of the scenes: 15% tested, 15% validating (18% of the rest), the others trained on;
# every instruction of a scene falls on its scene's side.
kind: random
repeats: 1
test_fraction: 0.15
val_fraction: 0.18
seed: 0
folds: null
