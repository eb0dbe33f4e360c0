# Modality features concatenated into one MLP head.
name: early
modality_dropout: 0.0
