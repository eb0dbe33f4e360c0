# The paper's multimodal network: TT-GRU (vision) + audio CNN + haptic CNN + learned fusion layer.
# The TT-GRU is smaller than the paper's (conf/model/vision/ttgru_paper.yaml) so that the main job
# trains on a CPU; `model/fusion=late` etc. swap the fusion.
defaults:
  - /classifier_schema@_here_
  - vision: ttgru_cpu
  - fusion: learned
name: fusion
schedule: joint     # joint (the paper's) | staged (modality networks frozen, then the fusion) | late
modalities: [vision, audio, haptic]
audio:
  dropout: 0.3
haptic:
  dropout: 0.3
