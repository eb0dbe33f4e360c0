# Subject-based 4-fold CV of the cereal recordings: the sorted subjects are dealt round-robin to 4
# fold-groups; fold k tests group k, validates on group k+1 (mod 4), trains on the rest.
kind: group
k: 4
folds: null
