# Per-modality classifiers, probabilities combined by mean, product or learned weights.
name: late
combine: mean
modality_dropout: 0.0
