"""Gaussian observation densities of HMM states, with the M-step of Baum-Welch.

Each module maps frames ``x [..., D]`` (typically ``[B, T, D]``) to ``log_prob(x) [..., S]``, the natural
log density ``log b_s(x)`` of every state, ready for :mod:`mmnet.models.hmm.inference`. Parameters are
buffers (set them from data, e.g. ``emission.means.copy_(...)``; EM updates them in place), not
``nn.Parameter``\\ s: they are fitted by EM, not by gradient descent.

EM is split in two so that statistics can be summed over batches of sequences:
``statistics(x, gamma, mask)`` returns the sufficient statistics of frames weighted by their state
posteriors (accumulated in float64, whatever the module's dtype: variances from raw second moments lose
too much in float32), statistics of several batches add key by key, and ``update(stats)`` is the exact
M-step. ``m_step(x, gamma, mask)`` does both for one batch.

Covariances are kept positive definite by ``min_covar`` (hmmlearn's default, 1e-3): variances below it are
raised to it (diagonal), covariance eigenvalues below it are raised to it (full). That is the exact
M-step under the constraint "every variance >= min_covar", so EM stays monotone; it changes nothing
while the data's variances are larger. A state or mixture component with no posterior weight keeps its
parameters.

Initialisation: ``init_global(x)`` (the paper's: every state from the global mean and covariance of the
frames) and ``init_from_states(x, states)`` (per-state statistics of a hard assignment of frames to
states, such as a uniform segmentation of each sequence). Mixtures place their components by k-means.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

__all__ = ["DiagonalGaussian", "Emission", "FullGaussian", "GaussianMixture"]

LOG_2PI = math.log(2 * math.pi)
CHUNK = 1024  # frames per chunk of the log-density computation
COVARIANCES = ("diag", "full")


def _positive_int(name: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return value


def _by_chunks(fill, x: Tensor, width: int) -> Tensor:
    """``[N, width]`` filled chunk by chunk: ``fill(rows [n, D], out [n, width])`` over ``x [N, D]``.

    Keeps every temporary at ``CHUNK x D`` (reused from cache and the allocator) instead of ``N x D``
    (fresh memory each call); ``fill`` writes with in-place operations, so the result is differentiable.
    """
    out = x.new_empty(x.shape[0], width)
    for begin in range(0, x.shape[0], CHUNK):
        fill(x[begin : begin + CHUNK], out[begin : begin + CHUNK])
    return out


def _diag_log_density(x: Tensor, means: Tensor, covars: Tensor) -> Tensor:
    """``log N(x; means[k], diag(covars[k]))`` for ``x [N, D]``, ``means, covars [K, D]``: ``[N, K]``.

    Expands the square into two matmuls; centring on the mean of the means first keeps the expansion
    accurate in float32.
    """
    centre = means.mean(0)
    mc = means - centre
    precision = covars.reciprocal()
    constant = -0.5 * ((mc * mc * precision).sum(-1) + covars.log().sum(-1) + x.shape[-1] * LOG_2PI)
    quadratic, linear = -0.5 * precision.T, (mc * precision).T

    def fill(rows: Tensor, out: Tensor) -> None:
        xc = rows - centre
        out.copy_(constant.expand_as(out)).addmm_(xc * xc, quadratic).addmm_(xc, linear)

    return _by_chunks(fill, x, means.shape[0])


def _full_log_density(x: Tensor, means: Tensor, covars: Tensor) -> Tensor:
    """``log N(x; means[k], covars[k])`` for ``x [N, D]``, ``means [K, D]``, ``covars [K, D, D]``: ``[N, K]``.

    Uses the Cholesky factor ``covars[k] = L L^T``: the Mahalanobis term is ``|L^{-1} (x - mu)|^2`` and
    ``log det = 2 sum log diag L``; one ``[rows, D]`` matmul per component.

    Raises:
        ValueError: if a covariance is not positive definite.
    """
    chol, info = torch.linalg.cholesky_ex(covars)
    if bool((info > 0).any()):
        bad = torch.nonzero(info > 0).flatten().tolist()
        raise ValueError(f"covariances {bad} (flattened state/component index) are not positive definite")
    dim = x.shape[-1]
    eye = torch.eye(dim, dtype=covars.dtype, device=covars.device).expand_as(covars)
    inverse_t = torch.linalg.solve_triangular(chol, eye, upper=False).mT  # (L^{-1})^T
    constant = 2 * chol.diagonal(dim1=-2, dim2=-1).log().sum(-1) + dim * LOG_2PI

    def fill(rows: Tensor, out: Tensor) -> None:
        for k, (mu, inv) in enumerate(zip(means, inverse_t, strict=True)):
            out[:, k] = ((rows - mu) @ inv).square().sum(-1)
        out.add_(constant).mul_(-0.5)

    return _by_chunks(fill, x, means.shape[0])


def _moments(x: Tensor, weights: Tensor, full: bool) -> dict[str, Tensor]:
    """Weighted zeroth, first and second moments of frames ``x [N, D]`` under ``weights [N, K]`` (float64).

    Returns ``post [K]``, ``obs [K, D]`` and ``sq``: ``[K, D]`` (sum of w x^2) or ``[K, D, D]`` (sum of
    w x x^T).
    """
    x, weights = x.double(), weights.double()
    stats = {"post": weights.sum(0), "obs": weights.T @ x}
    if full:
        stats["sq"] = torch.stack([(x * w[:, None]).T @ x for w in weights.T])
    else:
        stats["sq"] = weights.T @ (x * x)
    return stats


def _floor_eigenvalues(covars: Tensor, floor: float) -> Tensor:
    """Raise the eigenvalues of symmetric ``covars [K, D, D]`` below ``floor`` to it (others untouched)."""
    values, vectors = torch.linalg.eigh(covars)
    low = values.amin(-1) < floor
    if bool(low.any()):
        v = vectors[low]
        covars = covars.clone()
        covars[low] = (v * values[low].clamp_min(floor)[:, None, :]) @ v.mT
    return covars


MIN_POSTERIOR = 1e-8
"""Expected frames below which a state's M-step keeps its parameters (see `_gaussian_update`)."""


def _gaussian_update(
    stats: dict[str, Tensor], means: Tensor, covars: Tensor, min_covar: float
) -> tuple[Tensor, Tensor]:
    """ML means and covariances ``[K, D]``, ``[K, D(, D)]`` from :func:`_moments`; empty ``K`` keep theirs."""
    post, full = stats["post"], stats["sq"].dim() == 3
    seen = post > MIN_POSTERIOR
    denom = post.clamp_min(torch.finfo(post.dtype).tiny)[:, None]
    new_means = stats["obs"] / denom
    if full:
        new_covars = stats["sq"] / denom[..., None] - new_means[:, :, None] * new_means[:, None, :]
        new_covars = 0.5 * (new_covars + new_covars.mT)
    else:
        new_covars = stats["sq"] / denom - new_means * new_means
    # A state seen by almost no frame (posterior mass far below one frame) gives moments that are all
    # rounding error, non-finite or ill-conditioned enough to break the eigendecomposition: it keeps its
    # parameters, as a state seen by none does.
    seen &= torch.isfinite(new_means).all(-1) & torch.isfinite(new_covars).flatten(1).all(-1)
    shape = (-1,) + (1,) * (covars.dim() - 1)
    new_means = torch.where(seen[:, None], new_means, means.double())
    new_covars = torch.where(seen.view(shape), new_covars, covars.double())
    floored = _floor_eigenvalues(new_covars, min_covar) if full else new_covars.clamp_min(min_covar)
    return new_means, floored


def _global_moments(x: Tensor, full: bool, min_covar: float) -> tuple[Tensor, Tensor]:
    """Mean ``[D]`` and (floored) covariance ``[D, D]`` or variances ``[D]`` of frames ``x [N, D]``."""
    if x.dim() != 2 or x.shape[0] < 1:
        raise ValueError(f"frames must be [N, D] with N >= 1, got shape {tuple(x.shape)}")
    stats = _moments(x, x.new_ones(x.shape[0], 1), full)
    mean, covar = _gaussian_update(stats, x.new_zeros(1, x.shape[1]), x.new_ones(1, x.shape[1]), min_covar)
    return mean[0], covar[0]


def _kmeans(x: Tensor, k: int, generator: torch.Generator | None, n_iter: int = 10) -> Tensor:
    """Lloyd's k-means of ``x [N, D]`` from ``k`` distinct random frames: cluster ids ``[N]`` long."""
    n = x.shape[0]
    if n <= k:
        return torch.arange(n, device=x.device)
    order = torch.randperm(n, generator=generator, device=generator.device if generator else "cpu")
    centres = x[order[:k].to(x.device)].clone()
    labels = torch.cdist(x, centres).argmin(1)
    for _ in range(n_iter):
        counts = torch.bincount(labels, minlength=k)
        sums = torch.zeros_like(centres).index_add_(0, labels, x)
        filled = counts > 0
        centres[filled] = sums[filled] / counts[filled, None].to(x.dtype)
        labels = torch.cdist(x, centres).argmin(1)
    return labels


class Emission(nn.Module):
    """Base of the state densities: checks arguments and flattens frames for the statistics.

    Subclasses define ``log_prob``, ``statistics``, ``update``, ``init_global`` and ``init_from_states``
    (documented there).
    """

    def __init__(self, n_states: int, dim: int, min_covar: float) -> None:
        super().__init__()
        self.n_states = _positive_int("n_states", n_states)
        self.dim = _positive_int("dim", dim)
        if not isinstance(min_covar, int | float) or not min_covar >= 0:
            raise ValueError(f"min_covar must be a number >= 0, got {min_covar!r}")
        self.min_covar = float(min_covar)

    def _frames(self, x: Tensor) -> Tensor:
        """``x [..., D]`` as ``[N, D]`` in the module's dtype."""
        if x.dim() < 1 or x.shape[-1] != self.dim:
            raise ValueError(f"x must be [..., D] = [..., {self.dim}], got shape {tuple(x.shape)}")
        return x.reshape(-1, self.dim).to(self.means.dtype)

    def _weighted_frames(self, x: Tensor, gamma: Tensor, mask: Tensor | None) -> tuple[Tensor, Tensor]:
        """Real frames ``[N, D]`` and their posteriors ``[N, S]`` (padding dropped, not zero-weighted)."""
        lead = x.shape[:-1]
        if gamma.shape != (*lead, self.n_states):
            raise ValueError(f"gamma must be [..., S] = {(*lead, self.n_states)}, got {tuple(gamma.shape)}")
        frames, gamma = self._frames(x), gamma.reshape(-1, self.n_states)
        if mask is not None:
            if mask.shape != lead or mask.dtype != torch.bool:
                raise ValueError(
                    f"mask must be bool of shape {tuple(lead)}, got {mask.dtype} {tuple(mask.shape)}"
                )
            keep = mask.reshape(-1)
            frames, gamma = frames[keep], gamma[keep]
        return frames, gamma

    def _one_hot(self, x: Tensor, states: Tensor) -> Tensor:
        """Check a hard assignment ``states [N]`` of frames ``x [N, D]``; return it as ``[N, S]`` weights."""
        if x.dim() != 2 or states.shape != x.shape[:1] or states.is_floating_point():
            raise ValueError(
                f"states must be integer [N] for frames [N, D], got {tuple(states.shape)} for "
                f"{tuple(x.shape)}"
            )
        if states.numel() and (int(states.min()) < 0 or int(states.max()) >= self.n_states):
            raise ValueError(
                f"states must lie in [0, {self.n_states}), got [{int(states.min())}, {int(states.max())}]"
            )
        return nn.functional.one_hot(states.long(), self.n_states).to(x.dtype)

    def log_prob(self, x: Tensor) -> Tensor:
        raise NotImplementedError

    def statistics(self, x: Tensor, gamma: Tensor, mask: Tensor | None = None) -> dict[str, Tensor]:
        raise NotImplementedError

    def update(self, stats: dict[str, Tensor]) -> None:
        raise NotImplementedError

    def m_step(self, x: Tensor, gamma: Tensor, mask: Tensor | None = None) -> None:
        """One M-step from one batch: ``update(statistics(x, gamma, mask))``."""
        self.update(self.statistics(x, gamma, mask))


class _SingleGaussian(Emission):
    """One Gaussian per state; ``full`` picks ``[S, D, D]`` covariances over ``[S, D]`` variances."""

    full: bool

    def __init__(self, n_states: int, dim: int, min_covar: float, dtype, device) -> None:
        super().__init__(n_states, dim, min_covar)
        kw = {"dtype": dtype, "device": device}
        self.register_buffer("means", torch.zeros(n_states, dim, **kw))
        covars = torch.eye(dim, **kw).repeat(n_states, 1, 1) if self.full else torch.ones(n_states, dim, **kw)
        self.register_buffer("covars", covars)

    def log_prob(self, x: Tensor) -> Tensor:
        """Log densities ``[..., S]`` of frames ``x [..., D]`` under every state."""
        density = _full_log_density if self.full else _diag_log_density
        return density(self._frames(x), self.means, self.covars).reshape(*x.shape[:-1], self.n_states)

    def statistics(self, x: Tensor, gamma: Tensor, mask: Tensor | None = None) -> dict[str, Tensor]:
        """Sufficient statistics of frames ``x [..., D]`` with state posteriors ``gamma [..., S]``.

        Args:
            x: frames.
            gamma: ``p(q_t = s | O)`` per frame (e.g. from :func:`mmnet.models.hmm.posteriors`).
            mask: bool ``[...]``, True on real frames; None when none is padding.

        Returns:
            float64 ``post [S]``, ``obs [S, D]`` and ``sq`` (``[S, D]`` or ``[S, D, D]``); add them over
            batches.
        """
        return _moments(*self._weighted_frames(x, gamma, mask), self.full)

    def update(self, stats: dict[str, Tensor]) -> None:
        """M-step from (summed) :meth:`statistics`: ML means and floored covariances, in place."""
        means, covars = _gaussian_update(stats, self.means, self.covars, self.min_covar)
        self.means.copy_(means)
        self.covars.copy_(covars)

    @torch.no_grad()
    def init_global(self, x: Tensor) -> None:
        """Every state from the global mean and covariance of frames ``x [N, D]`` (the paper's init)."""
        mean, covar = _global_moments(self._frames(x), self.full, self.min_covar)
        self.means.copy_(mean.expand_as(self.means))
        self.covars.copy_(covar.expand_as(self.covars))

    @torch.no_grad()
    def init_from_states(self, x: Tensor, states: Tensor) -> None:
        """Each state from its frames under a hard assignment ``states [N]`` of ``x [N, D]``.

        States without frames get the global statistics.
        """
        x = self._frames(x)
        self.init_global(x)
        self.update(_moments(x, self._one_hot(x, states), self.full))


class DiagonalGaussian(_SingleGaussian):
    """One Gaussian with diagonal covariance per state: ``means [S, D]``, ``covars [S, D]`` (variances).

    Args:
        n_states: ``S``.
        dim: ``D``, the frame size.
        min_covar: variance floor of the M-step.
        dtype, device: of the buffers.
    """

    full = False

    def __init__(self, n_states: int, dim: int, min_covar: float = 1e-3, *, dtype=None, device=None) -> None:
        super().__init__(n_states, dim, min_covar, dtype, device)


class FullGaussian(_SingleGaussian):
    """One Gaussian with full covariance per state: ``means [S, D]``, ``covars [S, D, D]``.

    The log density goes through the Cholesky factor of each covariance.

    Args:
        n_states: ``S``.
        dim: ``D``, the frame size.
        min_covar: eigenvalue floor of the M-step's covariances.
        dtype, device: of the buffers.
    """

    full = True

    def __init__(self, n_states: int, dim: int, min_covar: float = 1e-3, *, dtype=None, device=None) -> None:
        super().__init__(n_states, dim, min_covar, dtype, device)


class GaussianMixture(Emission):
    """``M`` Gaussians per state (the paper's Eq. 2): ``b_s(x) = sum_m c_sm N(x; mu_sm, Sigma_sm)``.

    Buffers: ``weights [S, M]`` (``c_sm``, rows sum to 1), ``means [S, M, D]``, ``covars [S, M, D]``
    (``covariance="diag"``) or ``[S, M, D, D]`` (``"full"``).

    Args:
        n_states: ``S``.
        n_components: ``M``.
        dim: ``D``, the frame size.
        covariance: ``"diag"`` or ``"full"``.
        min_covar: variance (eigenvalue) floor of the M-step.
        dtype, device: of the buffers.
    """

    def __init__(
        self,
        n_states: int,
        n_components: int,
        dim: int,
        covariance: str = "diag",
        min_covar: float = 1e-3,
        *,
        dtype=None,
        device=None,
    ) -> None:
        super().__init__(n_states, dim, min_covar)
        self.n_components = _positive_int("n_components", n_components)
        if covariance not in COVARIANCES:
            raise ValueError(f"covariance must be one of {COVARIANCES}, got {covariance!r}")
        self.full = covariance == "full"
        kw = {"dtype": dtype, "device": device}
        self.register_buffer("weights", torch.full((n_states, n_components), 1.0 / n_components, **kw))
        self.register_buffer("means", torch.zeros(n_states, n_components, dim, **kw))
        shape = (n_states, n_components)
        covars = torch.eye(dim, **kw).repeat(*shape, 1, 1) if self.full else torch.ones(*shape, dim, **kw)
        self.register_buffer("covars", covars)

    def _flat(self) -> tuple[Tensor, Tensor]:
        """Means ``[S M, D]`` and covariances ``[S M, D(, D)]`` of all components."""
        return self.means.reshape(-1, self.dim), self.covars.flatten(0, 1)

    def component_log_prob(self, x: Tensor) -> Tensor:
        """``log c_sm + log N(x; mu_sm, Sigma_sm)`` for frames ``x [..., D]``: ``[..., S, M]``.

        The joint log density of the frame and component ``m`` given state ``s``; :meth:`log_prob` is its
        logsumexp over ``m``, and its softmax over ``m`` the component responsibilities of the E-step.
        """
        density = _full_log_density if self.full else _diag_log_density
        log_dens = density(self._frames(x), *self._flat()) + self.weights.log().reshape(-1)
        return log_dens.reshape(*x.shape[:-1], self.n_states, self.n_components)

    def log_prob(self, x: Tensor) -> Tensor:
        """Log densities ``[..., S]`` of frames ``x [..., D]`` under every state."""
        return torch.logsumexp(self.component_log_prob(x), dim=-1)

    def statistics(self, x: Tensor, gamma: Tensor, mask: Tensor | None = None) -> dict[str, Tensor]:
        """Sufficient statistics of frames ``x [..., D]`` with state posteriors ``gamma [..., S]``.

        The posterior of (state, component) is ``gamma_t(s) * softmax_m(component_log_prob)``.

        Args:
            x: frames.
            gamma: ``p(q_t = s | O)`` per frame.
            mask: bool ``[...]``, True on real frames; None when none is padding.

        Returns:
            float64 ``post [S M]``, ``obs [S M, D]``, ``sq [S M, D(, D)]`` (components flattened
            state-major); add them over batches.
        """
        frames, gamma = self._weighted_frames(x, gamma, mask)
        with torch.no_grad():
            responsibility = torch.softmax(self.component_log_prob(frames).double(), dim=-1)
        weights = (gamma.double()[:, :, None] * responsibility).reshape(frames.shape[0], -1)
        return _moments(frames, weights, self.full)

    def update(self, stats: dict[str, Tensor]) -> None:
        """M-step from (summed) :meth:`statistics`: weights, means and floored covariances, in place.

        A state with no posterior weight keeps its weights; a component with none keeps its Gaussian
        (and gets weight 0).
        """
        means, covars = _gaussian_update(stats, *self._flat(), self.min_covar)
        post = stats["post"].reshape(self.n_states, self.n_components)
        total = post.sum(-1, keepdim=True)
        weights = torch.where(
            total > 0, post / total.clamp_min(torch.finfo(post.dtype).tiny), self.weights.double()
        )
        self.weights.copy_(weights)
        self.means.copy_(means.view_as(self.means))
        self.covars.copy_(covars.view_as(self.covars))

    @torch.no_grad()
    def init_global(self, x: Tensor, generator: torch.Generator | None = None) -> None:
        """Every state alike from frames ``x [N, D]``: component means by k-means of all frames, every
        covariance the global one, uniform weights.

        Args:
            x: frames.
            generator: for k-means' random start.
        """
        x = self._frames(x)
        mean, covar = _global_moments(x, self.full, self.min_covar)
        labels = _kmeans(x, self.n_components, generator)
        stats = _moments(x, nn.functional.one_hot(labels, self.n_components).to(x.dtype), full=False)
        counts = stats["post"][:, None]
        centres = torch.where(counts > 0, stats["obs"] / counts.clamp_min(1.0), mean)  # empty (N < M): mean
        self.means.copy_(centres.expand_as(self.means))
        self.covars.copy_(covar.expand_as(self.covars))
        self.weights.fill_(1.0 / self.n_components)

    @torch.no_grad()
    def init_from_states(self, x: Tensor, states: Tensor, generator: torch.Generator | None = None) -> None:
        """Each state from its frames under a hard assignment ``states [N]`` of ``x [N, D]``: its frames
        split by k-means into the components, whose statistics set weights, means and covariances.

        States without frames keep the :meth:`init_global` values; a component without frames keeps its
        Gaussian and gets weight 0.

        Args:
            x: frames.
            states: state id of each frame.
            generator: for k-means' random starts.
        """
        x = self._frames(x)
        one_hot = self._one_hot(x, states)
        self.init_global(x, generator)
        component = torch.zeros_like(states, dtype=torch.long)
        for s in range(self.n_states):
            rows = one_hot[:, s] > 0
            if bool(rows.any()):
                component[rows] = _kmeans(x[rows], self.n_components, generator)
        flat = states.long() * self.n_components + component
        self.update(
            _moments(x, nn.functional.one_hot(flat, self.n_states * self.n_components).to(x.dtype), self.full)
        )
