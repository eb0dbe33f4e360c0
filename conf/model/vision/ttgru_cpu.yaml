# A TT-GRU small enough for CPU training: hidden 256 = 4x4x4x4, input factored automatically.
in_factors: null
hidden_factors: [4, 4, 4, 4]
ranks: [1, 4, 4, 4, 1]
dropout: 0.2
