# The paper's fusion: each modality's class scores -> ReLU -> concatenate -> ReLU -> linear.
name: learned
modality_dropout: 0.0
depth: 0          # hidden Linear -> ReLU layers of the fusion MLP before its last layer (0: the paper's)
width: 64         # units of each hidden layer
