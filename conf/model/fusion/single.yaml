# One modality: a linear classifier on its encoder's output.
name: single
