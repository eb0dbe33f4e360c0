"""The classical HMM with Gaussian (mixture) emissions, trained by Baum-Welch on padded batches.

This is the per-label model of the paper (Sec. V-A): a left-to-right HMM initialised as in Eq. 1 with
every state at the label's global mean and covariance (:meth:`GaussianHMM.init_left_to_right`), refined
by exact EM (:meth:`GaussianHMM.fit`), scored by the forward algorithm (:meth:`GaussianHMM.score`, Eq. 3
picks the label of the best score) and decoded by Viterbi. For continuous recognition, combine the
trained labels' ``log_trans.exp()`` with :func:`mmnet.models.hmm.compose` and their emissions'
``log_prob`` with :meth:`mmnet.models.hmm.Composite.log_emission`.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence

import torch
from torch import Tensor, nn

from mmnet.models.hmm.emissions import (
    DiagonalGaussian,
    Emission,
    FullGaussian,
    GaussianMixture,
    _positive_int,
)
from mmnet.models.hmm.inference import forward, posteriors, viterbi
from mmnet.models.hmm.topology import left_to_right

__all__ = ["GaussianHMM", "pad_sequences"]

log = logging.getLogger(__name__)

EMISSIONS = ("diag", "full", "gmm")
EMISSION_INITS = ("global", "segments")


def pad_sequences(sequences: Sequence[Tensor]) -> tuple[Tensor, Tensor]:
    """Stack ``[T_i, D]`` sequences into a zero-padded ``[B, T_max, D]`` batch and ``lengths [B]`` long.

    Raises:
        ValueError: on an empty list, or sequences that are not ``[T_i >= 1, D]`` with one ``D``.
    """
    if len(sequences) == 0:
        raise ValueError("sequences must hold at least one [T, D] tensor")
    dims = {tuple(s.shape[1:]) for s in sequences}
    if any(s.dim() != 2 or s.shape[0] < 1 for s in sequences) or len(dims) != 1:
        raise ValueError(
            f"sequences must be [T_i >= 1, D] with one D, got shapes {[tuple(s.shape) for s in sequences]}"
        )
    lengths = torch.tensor([s.shape[0] for s in sequences], device=sequences[0].device)
    return nn.utils.rnn.pad_sequence(list(sequences), batch_first=True), lengths


class GaussianHMM(nn.Module):
    """An HMM with ``S`` states and Gaussian or Gaussian-mixture emissions over ``D``-dimensional frames.

    Buffers ``log_start [S]`` and ``log_trans [S, S]`` (uniform until initialised or set) and the emission
    module ``emission`` (:class:`DiagonalGaussian`, :class:`FullGaussian` or :class:`GaussianMixture`).
    Float32 and float64 both work (``dtype``); EM statistics are accumulated in float64 either way.

    Args:
        n_states: ``S``.
        dim: ``D``.
        emission: ``"diag"``, ``"full"`` or ``"gmm"``.
        n_components: mixture components per state (``"gmm"`` only; otherwise 1).
        mixture_covariance: ``"diag"`` or ``"full"`` covariances of the mixture components.
        min_covar: variance floor of the emission M-step (see :mod:`mmnet.models.hmm.emissions`).
        params: what EM updates, like hmmlearn's: any of ``"s"`` (start), ``"t"`` (transitions), ``"e"``
            (emissions).
        dtype, device: of the buffers.

    Raises:
        ValueError: on an unknown emission or ``params`` letter, or ``n_components != 1`` without "gmm".
    """

    def __init__(
        self,
        n_states: int,
        dim: int,
        emission: str = "diag",
        n_components: int = 1,
        mixture_covariance: str = "diag",
        min_covar: float = 1e-3,
        params: str = "ste",
        *,
        dtype=None,
        device=None,
    ) -> None:
        super().__init__()
        self.n_states = _positive_int("n_states", n_states)
        if emission not in EMISSIONS:
            raise ValueError(f"emission must be one of {EMISSIONS}, got {emission!r}")
        if emission != "gmm" and n_components != 1:
            raise ValueError(f"n_components must be 1 for emission={emission!r}, got {n_components!r}")
        if not isinstance(params, str) or set(params) - set("ste"):
            raise ValueError(f"params must be letters from 'ste', got {params!r}")
        self.params = params
        kw = {"dtype": dtype, "device": device}
        if emission == "diag":
            self.emission: Emission = DiagonalGaussian(n_states, dim, min_covar, **kw)
        elif emission == "full":
            self.emission = FullGaussian(n_states, dim, min_covar, **kw)
        else:
            self.emission = GaussianMixture(n_states, n_components, dim, mixture_covariance, min_covar, **kw)
        uniform = torch.full((n_states,), 1.0 / n_states, **kw).log()
        self.register_buffer("log_start", uniform.clone())
        self.register_buffer("log_trans", uniform.expand(n_states, n_states).clone())

    @property
    def dim(self) -> int:
        return self.emission.dim

    @torch.no_grad()
    def init_left_to_right(
        self,
        sequences: Sequence[Tensor],
        self_prob: float = 0.5,
        emission_init: str = "global",
        generator: torch.Generator | None = None,
    ) -> None:
        """The paper's initialisation: start in state 0, ``A(i, i) = A(i, i + 1) = 0.5``, last absorbing.

        Args:
            sequences: training sequences ``[T_i, D]``.
            self_prob: ``A(i, i)``.
            emission_init: ``"global"`` (the paper: every state from the global mean and covariance of all
                frames) or ``"segments"`` (each sequence cut into ``S`` equal parts, state ``s`` from the
                ``s``-th parts, HTK HInit-style).
            generator: for the k-means of mixture components.
        """
        if emission_init not in EMISSION_INITS:
            raise ValueError(f"emission_init must be one of {EMISSION_INITS}, got {emission_init!r}")
        x, lengths = pad_sequences(sequences)
        start, trans = left_to_right(
            self.n_states, self_prob, dtype=self.log_start.dtype, device=self.log_start.device
        )
        self.log_start.copy_(start.log())
        self.log_trans.copy_(trans.log())
        mask = torch.arange(x.shape[1], device=x.device) < lengths[:, None]
        frames = x[mask]
        extra = {"generator": generator} if isinstance(self.emission, GaussianMixture) else {}
        if emission_init == "global":
            self.emission.init_global(frames, **extra)
        else:
            position = torch.arange(x.shape[1], device=x.device) * self.n_states // lengths[:, None]
            self.emission.init_from_states(frames, position[mask], **extra)

    def _batches(
        self, sequences: Sequence[Tensor], batch_size: int | None
    ) -> Iterator[tuple[Tensor, Tensor, Tensor]]:
        """``(index, x [b, T, D], lengths [b])`` batches of similar lengths, moved to the model's device."""
        if batch_size is not None:
            _positive_int("batch_size", batch_size)
        order = sorted(range(len(sequences)), key=lambda i: sequences[i].shape[0], reverse=True)
        size = batch_size or max(len(order), 1)
        device, dtype = self.log_start.device, self.log_start.dtype
        for begin in range(0, len(order), size):
            index = order[begin : begin + size]
            x, lengths = pad_sequences([sequences[i] for i in index])
            if x.shape[-1] != self.dim:
                raise ValueError(f"sequences must have D = {self.dim} features, got {x.shape[-1]}")
            yield torch.tensor(index), x.to(device=device, dtype=dtype), lengths.to(device)

    def forward(self, x: Tensor, lengths: Tensor | None = None) -> Tensor:
        """Log-likelihoods ``[B]`` (nats) of a padded batch ``x [B, T, D]``; differentiable in ``x``."""
        return forward(self.log_start, self.log_trans, self.emission.log_prob(x), lengths)[1]

    @torch.no_grad()
    def score(self, sequences: Sequence[Tensor], batch_size: int | None = None) -> Tensor:
        """Log-likelihood ``log p(O | model)`` of each sequence ``[T_i, D]``: ``[N]``, in input order."""
        out = self.log_start.new_empty(len(sequences))
        for index, x, lengths in self._batches(sequences, batch_size):
            out[index.to(out.device)] = self(x, lengths)
        return out

    @torch.no_grad()
    def decode(
        self, sequences: Sequence[Tensor], batch_size: int | None = None
    ) -> tuple[list[Tensor], Tensor]:
        """Viterbi: the best state path ``[T_i]`` long of each sequence and its log-probability ``[N]``."""
        paths: list[Tensor | None] = [None] * len(sequences)
        scores = self.log_start.new_empty(len(sequences))
        for index, x, lengths in self._batches(sequences, batch_size):
            best, score = viterbi(self.log_start, self.log_trans, self.emission.log_prob(x), lengths)
            scores[index.to(scores.device)] = score
            for row, i in enumerate(index.tolist()):
                paths[i] = best[row, : int(lengths[row])]
        return paths, scores

    @torch.no_grad()
    def em_step(self, sequences: Sequence[Tensor], batch_size: int | None = None) -> float:
        """One Baum-Welch iteration over all sequences (E-step on padded batches, then the M-step).

        Start and transition probabilities become their expected counts normalised (zeros stay zero; a
        state never left keeps its row); the emission does its own M-step (``params`` says which parts
        are updated).

        Args:
            sequences: ``[T_i, D]`` tensors.
            batch_size: sequences per padded batch (None: all at once); the result does not depend on it.

        Returns:
            The total log-likelihood of the sequences under the parameters before the update (nats).
        """
        start = torch.zeros(self.n_states, dtype=torch.float64, device=self.log_start.device)
        trans = torch.zeros(self.n_states, self.n_states, dtype=torch.float64, device=start.device)
        stats: dict[str, Tensor] = {}
        total, skipped = 0.0, 0
        for _, x, lengths in self._batches(sequences, batch_size):
            gamma, xi_sum, log_likelihood = posteriors(
                self.log_start, self.log_trans, self.emission.log_prob(x), lengths
            )
            # a sequence the model cannot produce at all (no finite path) carries no statistics
            usable = torch.isfinite(log_likelihood)
            skipped += int((~usable).sum())
            gamma = torch.where(usable[:, None, None], gamma, 0.0)
            xi_sum = torch.where(usable[:, None, None], xi_sum, 0.0)
            total += float(log_likelihood[usable].double().sum())
            start += gamma[:, 0].double().sum(0)
            trans += xi_sum.double().sum(0)
            if "e" in self.params:
                mask = (torch.arange(x.shape[1], device=x.device) < lengths[:, None]) & usable[:, None]
                for key, value in self.emission.statistics(x, gamma, mask).items():
                    stats[key] = stats[key] + value if key in stats else value
        if skipped:
            log.warning(
                "Baum-Welch: %d of %d sequences have no finite path; left out", skipped, len(sequences)
            )
        if not float(start.sum()) > 0:  # no usable sequence: nothing to re-estimate from
            return total
        if "s" in self.params:
            self.log_start.copy_((start / start.sum()).log())
        if "t" in self.params:
            rows = trans.sum(-1, keepdim=True)
            new = torch.where(
                rows > 0, trans / rows.clamp_min(torch.finfo(trans.dtype).tiny), self.log_trans.exp().double()
            )
            self.log_trans.copy_(new.log())
        if "e" in self.params:
            self.emission.update(stats)
        return total

    def fit(
        self,
        sequences: Sequence[Tensor],
        n_iter: int = 20,
        tol: float = 1e-4,
        progress: bool = False,
        batch_size: int | None = None,
    ) -> list[float]:
        """Baum-Welch from the current parameters (initialise first, e.g. :meth:`init_left_to_right`).

        Stops after ``n_iter`` iterations, or once an iteration gains less than ``tol`` nats of total
        log-likelihood (hmmlearn's rule).

        Args:
            sequences: training sequences ``[T_i, D]``.
            n_iter: most EM iterations.
            tol: convergence threshold on the gain, nats.
            progress: print each iteration's log-likelihood.
            batch_size: sequences per padded batch (None: all).

        Returns:
            The total log-likelihood before each iteration's update, non-decreasing up to rounding.
        """
        _positive_int("n_iter", n_iter)
        history: list[float] = []
        for i in range(n_iter):
            history.append(self.em_step(sequences, batch_size))
            if progress:
                print(f"Baum-Welch iteration {i + 1}: total log-likelihood {history[-1]:.6f}")
            if len(history) > 1 and history[-1] - history[-2] < tol:
                break
        return history
