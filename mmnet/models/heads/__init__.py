"""Differentiable sequence heads on per-frame encoders: CTC and a hybrid neural HMM.

Both read ``[B, T, D]`` frame features (an encoder's ``sequence`` output) with ``lengths [B]`` and produce
frame labels ``[B, T]`` (``-1`` on padding) for continuous sub-action segmentation.
"""

from mmnet.models.heads.ctc import CTCHead, check_transcripts, transcript_from_frames
from mmnet.models.heads.hmm import HMMHead

__all__ = ["CTCHead", "HMMHead", "check_transcripts", "transcript_from_frames"]
