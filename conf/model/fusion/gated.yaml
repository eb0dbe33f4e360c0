# Not in the paper: a gate weighs each modality's projected features per example.
name: gated
modality_dropout: 0.0
