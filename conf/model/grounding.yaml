# The sorting paper's visual localisation (Sec. 5.1, after the one-stage grounding of its ref. [32]):
# Bi-GRU + word attention for the text, a small Darknet-style backbone from scratch with three levels,
# the paper's hierarchical fusion, a YOLO-style anchor head.
defaults:
  - /grounding_schema@_here_
  - _self_
name: grounding
widths: [16, 32, 64, 128, 256]
blocks: [1, 2, 2, 2]
text_hidden: 128
fusion: [128, 128, 64]
head: 128
anchors: 3
box_weight: 1.0
candidate_ratio: 0.1
candidate_iou: 0.3
