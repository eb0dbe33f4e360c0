# The paper's fusion: each modality's class scores -> ReLU -> concatenate -> ReLU -> linear.
name: learned
modality_dropout: 0.0
