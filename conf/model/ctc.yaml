# Not in the paper: a temporal convolutional network over the audio and pose features with a CTC
# head over the sub-action transcript; best-path decoding, frames segmented by forced alignment of the decoded transcript.
defaults:
  - /segmenter_schema@_here_
  - _self_
name: ctc
kind: neural
modalities: [audio, pose]
fusion: early
head: ctc
supervision: transcript
frame_stride: 4
encoder:               # MS-TCN-like dilated residual convolutions, receptive field 8.4 s at 30 Hz;
  name: tcn            # model.encoder.name=bigru for a Bi-GRU (about 14x slower per training step on a CPU)
  hidden: 64
  layers: 6
  kernel: 5
  dropout: 0.1
