# The paper's baseline: the VGGish architecture, trained from scratch on 0.96 s log-mel patches
# (64 bands, 16 kHz). No pretrained weights can be loaded here. width 0.25 scales its channels for a CPU;
# model.width=1.0 is the published network (72 M parameters).
defaults:
  - /contents_schema@_here_
  - _self_
name: vggish
kind: vggish
width: 0.25
dropout: 0.0
