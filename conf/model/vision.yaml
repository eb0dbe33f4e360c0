# TT-GRU on the video frames alone.
defaults:
  - vision: ttgru_cpu
  - fusion: single
name: vision
modalities: [vision]
