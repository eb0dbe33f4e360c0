# The paper's audio CNN alone.
defaults:
  - /classifier_schema@_here_
  - fusion: single
name: audio
modalities: [audio]
audio:
  dropout: 0.3
