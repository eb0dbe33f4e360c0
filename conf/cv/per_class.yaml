# The bottle paper's protocol: 5:1 train/test per class, whole trials (all four actions of a trial on
# one side); a 4:1 split of the training trials validates. repeats > 1 draws more splits (seed + i).
kind: per_class
repeats: 1
seed: 0
folds: null
