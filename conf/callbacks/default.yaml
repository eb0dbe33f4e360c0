# ModelCheckpoint (best on val_acc, and last) is always on; early stopping watches val_acc.
early_stopping:
  enabled: false
  patience: 10
