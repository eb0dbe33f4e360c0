# Object-based 5-fold CV: fold k tests the k-th object (alphabetical) of every category and validates
# on the (k+1 mod 5)-th. folds: null runs all five; cv.folds=[0] runs one.
kind: object
validation: objects   # none: train on the 4 non-test objects, fixed epochs, keep the last (the paper)
k: 5
folds: null
