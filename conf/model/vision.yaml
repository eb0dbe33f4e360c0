# TT-GRU on the video frames alone.
defaults:
  - classifier_schema
  - vision: ttgru_cpu
  - fusion: single
name: vision
modalities: [vision]
