# The paper's haptic CNN alone.
defaults:
  - fusion: single
name: haptic
modalities: [haptic]
haptic:
  dropout: 0.3
