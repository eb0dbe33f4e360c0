"""Data layer: on-disk layouts, synthetic generators, features, cache, folds and datamodules."""
