"""Models: TT matrices, per-modality encoders, fusions and the multimodal classifier.

Nothing here reads files or imports :mod:`mmnet.data`: models are sized from the datamodule's spec.
"""

from mmnet.models.classifier import MultimodalClassifier, build_classifier
from mmnet.models.encoders import TTGRU, AudioCNN, HapticCNN, VisionTTGRU
from mmnet.models.fusion import FUSIONS
from mmnet.models.tt import TTLinear, factorize

__all__ = [
    "FUSIONS",
    "TTGRU",
    "AudioCNN",
    "HapticCNN",
    "MultimodalClassifier",
    "TTLinear",
    "VisionTTGRU",
    "build_classifier",
    "factorize",
]
