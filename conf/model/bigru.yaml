# The paper's model: a Bi-GRU over the 21 MFCC frames and a softmax classifier (logits to the loss).
defaults:
  - /contents_schema@_here_
  - _self_
name: bigru
kind: bigru
hidden: 128
layers: 2
dropout: 0.1
