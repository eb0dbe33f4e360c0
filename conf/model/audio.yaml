# The paper's audio CNN alone.
defaults:
  - fusion: single
name: audio
modalities: [audio]
audio:
  dropout: 0.3
