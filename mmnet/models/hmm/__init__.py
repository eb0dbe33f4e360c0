"""Hidden Markov models in torch: batched log-space inference, Gaussian emissions, topologies, Baum-Welch.

- :mod:`~mmnet.models.hmm.inference`: :func:`forward` (differentiable), :func:`backward`,
  :func:`posteriors`, :func:`viterbi` over padded batches ``[B, T, S]``, on CPU or GPU;
- :mod:`~mmnet.models.hmm.emissions`: diagonal, full and mixture Gaussian state densities with an
  M-step;
- :mod:`~mmnet.models.hmm.topology`: the paper's left-to-right model, composite networks (free loop,
  grammars) and frame labelling;
- :mod:`~mmnet.models.hmm.gaussian_hmm`: :class:`GaussianHMM`, the trainable classical HMM.

Nothing here imports :mod:`mmnet.data`.
"""

from mmnet.models.hmm.emissions import DiagonalGaussian, Emission, FullGaussian, GaussianMixture
from mmnet.models.hmm.gaussian_hmm import GaussianHMM, pad_sequences
from mmnet.models.hmm.inference import backward, forward, posteriors, viterbi
from mmnet.models.hmm.topology import Composite, Network, compose, frames_to_labels, free_loop, left_to_right

__all__ = [
    "Composite",
    "DiagonalGaussian",
    "Emission",
    "FullGaussian",
    "GaussianHMM",
    "GaussianMixture",
    "Network",
    "backward",
    "compose",
    "forward",
    "frames_to_labels",
    "free_loop",
    "left_to_right",
    "pad_sequences",
    "posteriors",
    "viterbi",
]
