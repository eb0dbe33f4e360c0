# The paper's haptic CNN alone.
defaults:
  - /classifier_schema@_here_
  - fusion: single
name: haptic
modalities: [haptic]
haptic:
  dropout: 0.3
