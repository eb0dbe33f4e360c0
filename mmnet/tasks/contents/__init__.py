"""Bottle contents (and fill level) from manipulation sounds: Bi-GRU over MFCC frames, VGGish."""
