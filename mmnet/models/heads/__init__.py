"""Differentiable sequence heads on per-frame encoders: CTC and a hybrid neural HMM.

Both read ``[B, T, D]`` frame features (an encoder's ``sequence`` output) with ``lengths [B]`` and produce
frame labels ``[B, T]`` (``-1`` on padding) for continuous sub-action segmentation. Trained from
transcripts, both share :mod:`mmnet.models.heads.segmental` (a length model, explicit-duration alignment
of a transcript and decoding through a label network).
"""

from mmnet.models.heads.ctc import CTCHead, check_transcripts, transcript_from_frames
from mmnet.models.heads.hmm import HMMHead
from mmnet.models.heads.segmental import LengthModel, Segmenter

__all__ = ["CTCHead", "HMMHead", "LengthModel", "Segmenter", "check_transcripts", "transcript_from_frames"]
