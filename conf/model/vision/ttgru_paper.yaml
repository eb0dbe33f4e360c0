# The paper's TT-GRU: input 90x120x3 = 32400 factored [2, 90, 90, 2], hidden 1296 = [6, 6, 6, 6], TT ranks 4.
in_factors: [2, 90, 90, 2]
hidden_factors: [6, 6, 6, 6]
ranks: [1, 4, 4, 4, 1]
dropout: 0.2
