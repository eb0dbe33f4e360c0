# A TT-GRU small enough for CPU training: hidden 256 = 4x4x4x4.
in_factors: [6, 6, 30, 30]   # of the 90x120x3 frame; the fastest grouping on a CPU (bench/ttgru.py)
hidden_factors: [4, 4, 4, 4]
ranks: [1, 4, 4, 4, 1]
dropout: 0.2
