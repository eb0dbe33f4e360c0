# TT-GRU on the video frames alone.
defaults:
  - /classifier_schema@_here_
  - vision: ttgru_cpu
  - fusion: single
name: vision
modalities: [vision]
