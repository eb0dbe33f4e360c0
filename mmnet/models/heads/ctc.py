"""CTC head: transcript supervision, best-path decoding and frame segmentation by forced alignment.

Conventions (shared with :mod:`mmnet.models.heads.hmm`):

- labels are ``0 .. n_labels - 1``; the garbage (background) class is an ordinary label, as in the free
  loop of Pieropan et al. where the garbage model is one of the sub-action models. Transcripts therefore
  include garbage runs (``transcript_from_frames`` keeps them unless told otherwise). A CTC blank is not a
  class: a trained CTC network is peaky and emits blank on most frames *inside* sub-actions too, so
  reading blank frames as garbage would label most of every sub-action as garbage.
- a transcript is the sequence of label runs, so consecutive duplicates are collapsed (``[a, a, b]`` ->
  ``[a, b]``): two abutting runs of one label are a single run of frame labels, and keeping the duplicate
  would force a blank frame between them and one extra frame of length (CTC needs ``T >= L + repeats``).
- frame labels are long ``[B, T]`` with ``-1`` on padding frames ``t >= lengths[b]``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torchaudio.functional as AF
from torch import nn
from torch.nn import functional as F

from mmnet.models.heads.segmental import Segmenter, runs
from mmnet.models.hmm.topology import Network
from mmnet.models.sequence import check_lengths

__all__ = ["CTCHead", "check_transcripts", "transcript_from_frames"]


def transcript_from_frames(
    frame_labels: torch.Tensor | Sequence[int], background: int | None = None
) -> list[int]:
    """The transcript (sequence of label runs) of one frame labelling.

    Args:
        frame_labels: ``[T]`` integer labels; negative entries (padding, ``-1``) are ignored.
        background: a label whose runs are dropped (the runs around them then merge when equal), or
            ``None`` to keep every run.

    Returns:
        The labels of the runs, in order, without consecutive duplicates.
    """
    labels = torch.as_tensor(frame_labels)
    if labels.ndim != 1 or labels.is_floating_point():
        raise ValueError(
            f"frame_labels must be a 1-D integer sequence, got {labels.dtype} {list(labels.shape)}"
        )
    keep = labels >= 0 if background is None else (labels >= 0) & (labels != background)
    return torch.unique_consecutive(labels[keep]).tolist()


def check_transcripts(transcripts: Sequence, batch: int, n_labels: int) -> list[list[int]]:
    """Validate a batch of transcripts and collapse their consecutive duplicates.

    Args:
        transcripts: ``batch`` label sequences (lists or 1-D integer tensors) with labels in
            ``[0, n_labels)``.
        batch: batch size ``B``.
        n_labels: number of labels.

    Returns:
        ``B`` lists of labels without consecutive duplicates.
    """
    if isinstance(transcripts, torch.Tensor) or len(transcripts) != batch:
        raise ValueError(
            f"transcripts must be a sequence of {batch} label sequences, got {type(transcripts)}"
        )
    out = []
    for labels in transcripts:
        labels = torch.as_tensor(labels)
        labels = labels.long().flatten() if labels.numel() == 0 else labels
        if (
            labels.ndim != 1
            or labels.is_floating_point()
            or bool(((labels < 0) | (labels >= n_labels)).any())
        ):
            raise ValueError(
                f"transcripts must hold 1-D label sequences in [0, {n_labels}), got {labels.tolist()}"
            )
        out.append(torch.unique_consecutive(labels).tolist())
    return out


def _fill_blanks(path: torch.Tensor, log_probs: torch.Tensor, blank: int) -> torch.Tensor:
    """Frame labels from a forced-alignment path by giving every blank frame to a neighbouring token.

    Leading (trailing) blanks take the first (last) token. A blank run between tokens ``a`` and ``b`` is
    split where the summed log posterior of ``a`` before the split plus ``b`` after it is largest: the
    boundary between two aligned tokens lies somewhere in the blanks between them, and the non-blank
    posteriors there still say which side each frame resembles (a midpoint split would assume spikes in
    the middle of their segments).

    Args:
        path: long ``[T]``, tokens and blanks, at least one token.
        log_probs: ``[T, C]`` log posteriors (blank included).
        blank: the blank index.

    Returns:
        Long ``[T]`` labels.
    """
    labels = path.clone()
    at = (labels != blank).nonzero().flatten()
    labels[: at[0]] = labels[at[0]]
    labels[at[-1] + 1 :] = labels[at[-1]]
    for gap in (at.diff() > 1).nonzero().flatten().tolist():
        start, stop = int(at[gap]) + 1, int(at[gap + 1])
        a, b = int(labels[start - 1]), int(labels[stop])
        before = F.pad(log_probs[start:stop, a].cumsum(0), (1, 0))
        after = F.pad(log_probs[start:stop, b].flip(0).cumsum(0), (1, 0)).flip(0)
        split = start + int((before + after).argmax())
        labels[start:split] = a
        labels[split:stop] = b
    return labels


def _ctc_nll(
    log_scores: torch.Tensor, targets: list[list[int]], lengths: torch.Tensor, blank: int
) -> torch.Tensor:
    """Summed CTC negative log-likelihood of ``[T, B, C]`` log scores, with the right gradient whatever
    function of the network's outputs they are.

    ``torch.nn.functional.ctc_loss`` returns, as the gradient with respect to its inputs, ``exp(input) -
    occupancy``: the gradient with respect to the logits of a log-softmax that its kernels fold in, right
    only when the inputs are a log-softmax of the parameters. The true gradient is ``-occupancy``; the
    detached ``exp(input) * input`` term takes the ``exp(input)`` away without changing the value.
    """
    target_lengths = torch.tensor([len(t) for t in targets], dtype=torch.long)
    flat = torch.tensor([label for t in targets for label in t], dtype=torch.long, device=log_scores.device)
    nll = F.ctc_loss(log_scores, flat, lengths, target_lengths, blank=blank, reduction="sum")
    steps = torch.arange(log_scores.shape[0], device=log_scores.device)
    valid = (steps[:, None] < lengths.to(log_scores.device))[..., None]
    weight = torch.where(valid, log_scores.detach().exp(), 0.0)
    correction = (weight * log_scores).sum()
    return nll - correction + correction.detach()


class CTCHead(nn.Module):
    """Linear layer to ``n_labels + 1`` per-frame log posteriors, the last one (index ``n_labels``) blank.

    Args:
        in_features: ``D``, features per frame (an encoder's ``out_features``).
        n_labels: number of labels, garbage included.
        alignment: ``free``, CTC over the whole sequence (the sum over every alignment of its
            transcript); ``segmental``, CTC within the segments of the transcript's best explicit-duration
            alignment (:meth:`loss`).
        length_std: standard deviation of the log segment length of the length model (``segmental``).
        min_frames: shortest segment of an alignment or a decoding (``segmental``; 3, like the HMM head's
            3-state label models: a label the network has stopped predicting keeps a few frames to learn
            from instead of shrinking to one).
    """

    def __init__(
        self,
        in_features: int,
        n_labels: int,
        alignment: str = "free",
        length_std: float = 0.7,
        min_frames: int = 3,
    ) -> None:
        super().__init__()
        if isinstance(n_labels, bool) or int(n_labels) != n_labels or n_labels < 1:
            raise ValueError(f"n_labels must be a positive integer, got {n_labels!r}")
        if alignment not in ("free", "segmental"):
            raise ValueError(f"alignment must be 'free' or 'segmental', got {alignment!r}")
        self.n_labels = int(n_labels)
        self.blank = self.n_labels
        self.alignment = alignment
        self.linear = nn.Linear(in_features, self.n_labels + 1)
        self.segmenter = Segmenter(self.n_labels, min_frames=min_frames, length_std=length_std)

    def label_log_posteriors(self, log_probs: torch.Tensor) -> torch.Tensor:
        """``[B, T, L]`` label log posteriors given that a frame is not blank (the blank's share removed and
        the labels renormalised) of ``[B, T, L + 1]`` log posteriors."""
        labels = log_probs[..., : self.blank]
        return labels - labels.logsumexp(dim=-1, keepdim=True)

    def log_probs(self, features: torch.Tensor) -> torch.Tensor:
        """Args: features: ``[B, T, D]``. Returns: ``[B, T, n_labels + 1]`` log posteriors (blank last)."""
        if not isinstance(features, torch.Tensor) or features.ndim != 3:
            raise ValueError(
                f"features must be a [B, T, D] tensor, got {getattr(features, 'shape', features)}"
            )
        return self.linear(features).log_softmax(dim=-1)

    def loss(
        self,
        features: torch.Tensor,
        lengths: torch.Tensor | None,
        targets: Sequence,
        flat_start: bool = False,
    ) -> torch.Tensor:
        """CTC negative log-likelihood of the transcripts, per valid frame.

        ``alignment="free"``: torch's CTC over each whole sequence. ``alignment="segmental"``: the
        transcript is first aligned to the frames by explicit-duration Viterbi on the label scores
        (:class:`~mmnet.models.heads.segmental.Segmenter`: non-blank label posteriors over the running
        label frequency of the alignments, a log-normal length model). The loss is then CTC within each
        segment, the segment's label its single target, plus the negative log posterior of each frame's
        segment label given that the frame is not blank (the non-blank posteriors renormalised). The
        output factors as ``p(token) = p(not blank) p(label | not blank)``: the first term trains where
        tokens fire, now inside their segments (its gradient reaches ``p(not blank)`` only: the label
        factor is held fixed in it), and the second gives the label factor a target on every frame, also
        where CTC puts blank (there CTC pushes every label down alike, so that a peaky network's label
        factor would say nothing about the frames between its spikes). Segmentation reads the label
        factor.

        Args:
            features: ``[B, T, D]``.
            lengths: long ``[B]`` frames per sequence (``None``: all ``T``).
            targets: ``B`` transcripts (label sequences, collapsed here); each no longer than its sequence.
            flat_start: ``segmental``: align on the length model alone (a uniform segmentation).

        Returns:
            Scalar ``sum_b -log p(targets_b | x_b) / sum_b lengths_b`` (nats per frame).
        """
        log_probs = self.log_probs(features)
        lengths = check_lengths(lengths, features.shape[0], features.shape[1])
        targets = check_transcripts(targets, features.shape[0], self.n_labels)
        if self.alignment == "segmental":
            return self._segmental_loss(log_probs, lengths, targets, flat_start)
        target_lengths = torch.tensor([len(t) for t in targets], dtype=torch.long)
        if bool((target_lengths > lengths.cpu()).any()):
            raise ValueError(
                f"targets must not be longer than their sequences: {target_lengths.tolist()} labels for "
                f"{lengths.tolist()} frames"
            )
        flat = torch.tensor([label for t in targets for label in t], dtype=torch.long, device=features.device)
        nll = F.ctc_loss(
            log_probs.transpose(0, 1), flat, lengths, target_lengths, blank=self.blank, reduction="sum"
        )
        return nll / lengths.sum()

    def _segmental_loss(
        self, log_probs: torch.Tensor, lengths: torch.Tensor, targets: list[list[int]], flat_start: bool
    ) -> torch.Tensor:
        """Per-segment CTC and frame label loss on the explicit-duration alignment (:meth:`loss`)."""
        if any(len(t) == 0 for t in targets):
            raise ValueError("transcripts must not be empty")
        label_log_post = self.label_log_posteriors(log_probs)
        scores = self.segmenter.scores(label_log_post)
        aligned = self.segmenter.align(scores, lengths, targets, flat=flat_start, update=self.training)
        valid = aligned >= 0
        label_nll = -label_log_post.gather(2, aligned.clamp(min=0)[..., None])[..., 0][valid].sum()
        aligned = aligned.cpu()
        # p(token) = p(not blank) p(label | not blank): CTC trains the first factor only
        not_blank = log_probs[..., : self.blank].logsumexp(dim=-1, keepdim=True)
        tokens = torch.cat([not_blank + label_log_post.detach(), log_probs[..., self.blank :]], dim=-1)
        pieces, labels = [], []
        for b, n in enumerate(lengths.tolist()):
            start = 0
            for label, size in runs(aligned[b, :n].numpy()):
                pieces.append(tokens[b, start : start + size])
                labels.append([label])
                start += size
        sizes = torch.tensor([len(p) for p in pieces], dtype=torch.long)
        segments = nn.utils.rnn.pad_sequence(pieces)  # [longest, segments, C]
        return (_ctc_nll(segments, labels, sizes, self.blank) + label_nll) / lengths.sum()

    @torch.no_grad()
    def decode_segments(
        self, features: torch.Tensor, lengths: torch.Tensor | None = None, network: Network | None = None
    ) -> torch.Tensor:
        """Frame labels of the best explicit-duration segmentation along ``network`` (``None``: the free
        loop) on the non-blank label scores (:class:`~mmnet.models.heads.segmental.Segmenter`).

        Args:
            features: ``[B, T, D]``.
            lengths: long ``[B]`` (``None``: all ``T``).
            network: a label network over this head's labels (the task grammar, say).

        Returns:
            Long ``[B, T]`` frame labels, ``-1`` on padding.
        """
        lengths = check_lengths(lengths, features.shape[0], features.shape[1])
        log_post = self.label_log_posteriors(self.log_probs(features))
        return self.segmenter.decode(self.segmenter.scores(log_post), lengths, network)

    @torch.no_grad()
    def decode(self, features: torch.Tensor, lengths: torch.Tensor | None = None) -> list[list[int]]:
        """Best-path transcripts: per-frame argmax, repeats collapsed, blanks dropped.

        Args:
            features: ``[B, T, D]``.
            lengths: long ``[B]`` (``None``: all ``T``).

        Returns:
            ``B`` label lists (a label can repeat when the best path has a blank between two runs of it).
        """
        lengths = check_lengths(lengths, features.shape[0], features.shape[1]).tolist()
        return self._best_paths(self.log_probs(features).cpu(), lengths)

    def _best_paths(self, log_probs: torch.Tensor, lengths: list[int]) -> list[list[int]]:
        """Best-path transcripts of ``[B, T, C]`` log posteriors."""
        out = []
        for path, length in zip(log_probs.argmax(dim=-1), lengths, strict=True):
            tokens = torch.unique_consecutive(path[:length])
            out.append(tokens[tokens != self.blank].tolist())
        return out

    @torch.no_grad()
    def segment(
        self, features: torch.Tensor, lengths: torch.Tensor | None = None, transcripts: Sequence | None = None
    ) -> torch.Tensor:
        """Frame labels by forced alignment of a transcript, blank frames given to neighbouring tokens.

        Args:
            features: ``[B, T, D]``.
            lengths: long ``[B]`` (``None``: all ``T``).
            transcripts: ``B`` transcripts to align (collapsed here; each no longer than its sequence), or
                ``None`` to align the best-path transcripts (:meth:`decode`). An empty transcript (nothing
                decoded) is replaced by the single label with the highest summed log posterior.

        Returns:
            Long ``[B, T]`` frame labels, ``-1`` on padding.
        """
        log_probs = self.log_probs(features).cpu()
        batch, steps = features.shape[:2]
        lengths = check_lengths(lengths, batch, steps).tolist()
        if transcripts is None:
            transcripts = self._best_paths(log_probs, lengths)
        transcripts = check_transcripts(transcripts, batch, self.n_labels)
        labels = torch.full((batch, steps), -1, dtype=torch.long)
        for b, (tokens, length) in enumerate(zip(transcripts, lengths, strict=True)):
            lp = log_probs[b, :length]
            if len(tokens) > length:
                raise ValueError(f"transcripts[{b}] has {len(tokens)} labels for {length} frames")
            tokens = tokens or [int(lp[:, : self.blank].sum(dim=0).argmax())]
            path, _ = AF.forced_align(lp[None], torch.tensor([tokens], dtype=torch.int32), blank=self.blank)
            labels[b, :length] = _fill_blanks(path[0].long(), lp, self.blank)
        return labels.to(features.device)
