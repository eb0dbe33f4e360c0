# Not in the paper: a temporal convolutional network over the audio and pose features with a
# differentiable HMM head (emissions from the network, loss = negative log forward likelihood),
# decoded by Viterbi through the free loop.
# Transcripts only (no boundary): model.supervision=transcript model.encoder.layers=3 data.batch_size=1
# trainer.max_epochs=30 optim.lr=1e-3: Viterbi training with a length model (each step trains on the
# transcript's best explicit-duration alignment), decoded with the length model through the task grammar.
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
transcript_loss: viterbi   # transcripts: viterbi (alignment + length model) or forward (the chain's likelihood)
warmup_epochs: 3           # transcripts: epochs trained on the flat start (a uniform segmentation)
length_std: 0.7            # transcripts: std of the log segment length
decoder: null          # null: segmental (explicit durations) for transcripts, frames (Viterbi) for frame labels
grammar: null          # null: the task grammar for transcripts, hmm.grammar for frame labels
encoder:               # MS-TCN-like dilated residual convolutions, receptive field 8.4 s at 30 Hz;
  name: tcn            # model.encoder.name=bigru for a Bi-GRU (about 14x slower per training step on a CPU)
  hidden: 64           # transcripts: layers=3 (1 s), so that a label is predicted from its own frames
  layers: 6
  kernel: 5
  dropout: 0.1
hmm:
  states: 3
  exit_prob: 0.05
  grammar: false
  state_priors: null   # null: scaled likelihoods for transcript-forward supervision, posteriors otherwise
