# Not in the paper: a temporal convolutional network over the audio and pose features with a
# differentiable HMM head (emissions
# from the network, loss = negative log forward likelihood), decoded by Viterbi through the free loop.
defaults:
  - /segmenter_schema@_here_
  - _self_
name: hmm_neural
kind: neural
modalities: [audio, pose]
fusion: early
head: hmm
supervision: frames    # or transcript: only the order of the sub-actions is known
frame_stride: 4        # 120 Hz features averaged to 30 Hz network steps
encoder:               # MS-TCN-like dilated residual convolutions, receptive field 8.4 s at 30 Hz;
  name: tcn            # model.encoder.name=bigru for a Bi-GRU (about 14x slower per training step on a CPU)
  hidden: 64
  layers: 6
  kernel: 5
  dropout: 0.1
hmm:
  states: 3
  exit_prob: 0.05
  grammar: false
  state_priors: null   # null: scaled likelihoods for transcript supervision, posteriors for frames
