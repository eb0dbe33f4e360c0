# Not in the paper: a temporal convolutional network over the audio and pose features with a CTC head
# trained from the sub-action transcripts alone. Each step aligns the transcript to the frames by
# explicit-duration Viterbi (a log-normal length model centred on the transcripts' mean segment length;
# a uniform segmentation for the first warmup_epochs), then trains CTC within each segment and each
# frame's label given that it is not blank; decoded with the length model through the task grammar.
# python train.py task=segment model=ctc data.batch_size=1 trainer.max_epochs=30 optim.lr=1e-3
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
transcript_loss: viterbi   # or forward: CTC over the whole recording (fires spikes away from the actions)
warmup_epochs: 3
length_std: 0.7
decoder: null              # null: segmental (explicit durations); frames: best path + forced alignment
grammar: null              # null: decode through the task grammar (order constraints of the boxes)
restarts: 2                # trainings per fold, the best on the validation transcripts kept: Viterbi
                           # training can settle in a wrong alignment (one fold of 8 did, seed 1)
encoder:               # dilated residual convolutions, receptive field 29 frames (1 s at 30 Hz): local
  name: tcn            # enough that a label is predicted from its own frames, not from where it sits
  hidden: 64
  layers: 3
  kernel: 5
  dropout: 0.1
