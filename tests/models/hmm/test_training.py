"""Emission densities and Baum-Welch against hmmlearn (float64, relative tolerance 1e-6).

hmmlearn's priors are set so that its M-step is plain maximum likelihood, like ours: ``GaussianHMM``
with ``covars_prior=0`` (its default 1e-2 is added to every variance's numerator; ``means_weight=0``,
``startprob_prior = transmat_prior = 1`` are already neutral), ``GMMHMM`` with its defaults, which are
neutral (``weights_prior=1``, ``means_weight=0``, diag ``covars_prior=-1.5, covars_weight=0``, full
``covars_prior=0, covars_weight=-(D + 2)``). ``min_covar`` only enters hmmlearn's initialisation, which
``init_params=""`` skips; our floor does not bind on this data. One difference is replicated instead:
``GMMHMM`` accumulates covariance statistics around the *old* component means, so its covariance is the
exact-EM one plus ``(mu_new - mu_old)(mu_new - mu_old)^T``; the test removes that term.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hmmlearn.hmm import GMMHMM
from hmmlearn.hmm import GaussianHMM as ReferenceHMM
from scipy.stats import multivariate_normal

from mmnet.models.hmm import (
    DiagonalGaussian,
    FullGaussian,
    GaussianHMM,
    GaussianMixture,
    pad_sequences,
)
from mmnet.models.hmm.emissions import CHUNK

S, D, M = 3, 2, 2
LENGTHS = [40, 55, 30, 47]
RTOL = 1e-6


def _spd(rng: np.random.Generator, *lead: int) -> np.ndarray:
    a = rng.normal(size=(*lead, D, D))
    return a @ np.swapaxes(a, -1, -2) / D + 0.5 * np.eye(D)


def _reference(emission: str, covariance: str, rng: np.random.Generator, left_to_right: bool = False):
    """An hmmlearn model with random, well-conditioned parameters, set up for one plain-ML EM step."""
    if emission == "gmm":
        ref = GMMHMM(S, n_mix=M, covariance_type=covariance, init_params="", params="stmcw", n_iter=1)
        ref.weights_ = rng.dirichlet(np.ones(M) * 3, size=S)
        ref.means_ = rng.normal(scale=2.0, size=(S, M, D))
        ref.covars_ = _spd(rng, S, M) if covariance == "full" else rng.uniform(0.5, 1.5, size=(S, M, D))
    else:
        ref = ReferenceHMM(
            S, covariance_type=covariance, init_params="", params="stmc", n_iter=1, covars_prior=0.0
        )
        ref.n_features = D  # hmmlearn sets it in fit; its covars_ property needs it before
        ref.means_ = rng.normal(scale=2.0, size=(S, D))
        ref.covars_ = _spd(rng, S) if covariance == "full" else rng.uniform(0.5, 1.5, size=(S, D))
    if left_to_right:
        ref.startprob_ = np.array([1.0, 0.0, 0.0])
        ref.transmat_ = np.array([[0.6, 0.4, 0.0], [0.0, 0.7, 0.3], [0.0, 0.0, 1.0]])
    else:
        ref.startprob_ = rng.dirichlet(np.ones(S) * 2)
        ref.transmat_ = rng.dirichlet(np.ones(S) * 2, size=S)
    return ref


def _ours(ref, emission: str, covariance: str) -> GaussianHMM:
    model = GaussianHMM(
        S,
        D,
        emission,
        n_components=M if emission == "gmm" else 1,
        mixture_covariance=covariance,
        dtype=torch.float64,
    )
    with np.errstate(divide="ignore"):
        model.log_start.copy_(torch.from_numpy(np.log(ref.startprob_)))
        model.log_trans.copy_(torch.from_numpy(np.log(ref.transmat_)))
    model.emission.means.copy_(torch.from_numpy(ref.means_))
    covars = ref.covars_ if emission == "gmm" or covariance == "full" else np.diagonal(ref.covars_, 0, 1, 2)
    model.emission.covars.copy_(torch.tensor(covars))
    if emission == "gmm":
        model.emission.weights.copy_(torch.from_numpy(ref.weights_))
    return model


def _sequences(ref, rng: np.random.Generator) -> list[np.ndarray]:
    return [ref.sample(n, random_state=int(rng.integers(1 << 31)))[0] for n in LENGTHS]


CASES = [
    ("diag", "diag", False),
    ("diag", "diag", True),
    ("full", "full", False),
    ("gmm", "diag", False),
    ("gmm", "full", False),
]


@pytest.mark.parametrize(("emission", "covariance", "left_to_right"), CASES)
def test_one_baum_welch_step_matches_hmmlearn(emission, covariance, left_to_right):
    rng = np.random.default_rng(11)
    ref = _reference(emission, covariance, rng, left_to_right)
    sequences = _sequences(ref, rng)
    model = _ours(ref, emission, covariance)
    old_means = ref.means_.copy()
    expected_ll = sum(ref.score(seq) for seq in sequences)

    total = model.em_step([torch.from_numpy(s) for s in sequences])
    ref.fit(np.concatenate(sequences), [len(s) for s in sequences])

    np.testing.assert_allclose(total, expected_ll, rtol=RTOL)
    np.testing.assert_allclose(model.log_start.exp().numpy(), ref.startprob_, rtol=RTOL, atol=1e-12)
    np.testing.assert_allclose(model.log_trans.exp().numpy(), ref.transmat_, rtol=RTOL, atol=1e-12)
    if left_to_right:
        assert (model.log_trans.exp()[torch.from_numpy(ref.transmat_ == 0)] == 0).all()
    np.testing.assert_allclose(model.emission.means.numpy(), ref.means_, rtol=RTOL)
    if emission == "gmm":
        np.testing.assert_allclose(model.emission.weights.numpy(), ref.weights_, rtol=RTOL)
        shift = ref.means_ - old_means
        offset = shift[..., :, None] * shift[..., None, :] if covariance == "full" else shift**2
        np.testing.assert_allclose(model.emission.covars.numpy(), ref.covars_ - offset, rtol=RTOL)
    elif covariance == "full":
        np.testing.assert_allclose(model.emission.covars.numpy(), ref.covars_, rtol=RTOL)
    else:
        np.testing.assert_allclose(
            model.emission.covars.numpy(), np.diagonal(ref.covars_, 0, 1, 2), rtol=RTOL
        )


def test_score_and_decode_match_hmmlearn():
    rng = np.random.default_rng(5)
    ref = _reference("full", "full", rng)
    sequences = _sequences(ref, rng)
    model = _ours(ref, "full", "full")
    tensors = [torch.from_numpy(s) for s in sequences]
    np.testing.assert_allclose(
        model.score(tensors, batch_size=3).numpy(), [ref.score(s) for s in sequences], rtol=RTOL
    )
    paths, scores = model.decode(tensors)
    for seq, path, score in zip(sequences, paths, scores, strict=True):
        ref_score, ref_path = ref.decode(seq, algorithm="viterbi")
        np.testing.assert_array_equal(path.numpy(), ref_path)
        np.testing.assert_allclose(score.item(), ref_score, rtol=RTOL)


@pytest.mark.parametrize(
    ("emission", "covariance"), [("diag", "diag"), ("full", "full"), ("gmm", "diag"), ("gmm", "full")]
)
@pytest.mark.parametrize("emission_init", ["global", "segments"])
def test_em_log_likelihood_is_non_decreasing(emission, covariance, emission_init):
    rng = np.random.default_rng(2)
    sequences = [
        torch.from_numpy(s) for s in _sequences(_reference("diag", "diag", rng, left_to_right=True), rng)
    ]
    model = GaussianHMM(
        S,
        D,
        emission,
        n_components=M if emission == "gmm" else 1,
        mixture_covariance=covariance,
        dtype=torch.float64,
    )
    model.init_left_to_right(
        sequences, emission_init=emission_init, generator=torch.Generator().manual_seed(0)
    )
    history = model.fit(sequences, n_iter=8, tol=float("-inf"))
    assert len(history) == 8
    assert np.all(np.diff(history) >= -1e-9 * np.abs(history[1:]))
    assert history[-1] > history[0]
    trans = model.log_trans.exp()
    assert (trans[torch.tensor([[0, 0, 1], [1, 0, 0], [1, 1, 0]], dtype=torch.bool)] == 0).all()


def test_init_left_to_right_is_the_papers():
    rng = np.random.default_rng(4)
    sequences = [torch.from_numpy(rng.normal(size=(n, D))) for n in LENGTHS]
    model = GaussianHMM(S, D, "full", dtype=torch.float64)
    model.init_left_to_right(sequences)
    torch.testing.assert_close(model.log_start.exp(), torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64))
    expected = torch.tensor([[0.5, 0.5, 0], [0, 0.5, 0.5], [0, 0, 1]], dtype=torch.float64)
    torch.testing.assert_close(model.log_trans.exp(), expected)
    frames = torch.cat(sequences)
    torch.testing.assert_close(model.emission.means, frames.mean(0).expand(S, D))
    cov = torch.cov(frames.T, correction=0)
    torch.testing.assert_close(model.emission.covars, cov.expand(S, D, D))


def test_batch_size_does_not_change_an_em_step():
    rng = np.random.default_rng(6)
    ref = _reference("gmm", "diag", rng)
    sequences = [torch.from_numpy(s) for s in _sequences(ref, rng)]
    whole, split = _ours(ref, "gmm", "diag"), _ours(ref, "gmm", "diag")
    np.testing.assert_allclose(whole.em_step(sequences), split.em_step(sequences, batch_size=1), rtol=1e-12)
    for a, b in zip(whole.state_dict().values(), split.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)


def test_float32_training_tracks_float64():
    rng = np.random.default_rng(9)
    sequences = [
        torch.from_numpy(s) for s in _sequences(_reference("diag", "diag", rng, left_to_right=True), rng)
    ]
    histories = []
    for dtype in (torch.float64, torch.float32):
        model = GaussianHMM(S, D, "diag", dtype=dtype)
        model.init_left_to_right(sequences)
        histories.append(model.fit(sequences, n_iter=5, tol=float("-inf")))
        assert model.emission.means.dtype == dtype
    np.testing.assert_allclose(histories[1], histories[0], rtol=1e-5)


def test_params_keep_start_and_transitions_fixed():
    rng = np.random.default_rng(1)
    sequences = [torch.from_numpy(rng.normal(size=(n, D))) for n in LENGTHS]
    model = GaussianHMM(S, D, params="e", dtype=torch.float64)
    model.init_left_to_right(sequences, emission_init="segments")
    start, trans, means = model.log_start.clone(), model.log_trans.clone(), model.emission.means.clone()
    model.fit(sequences, n_iter=2)
    assert torch.equal(model.log_start, start) and torch.equal(model.log_trans, trans)
    assert not torch.equal(model.emission.means, means)


def test_forward_is_differentiable_in_the_frames():
    rng = np.random.default_rng(3)
    model = _ours(_reference("diag", "diag", rng), "diag", "diag")
    x, lengths = pad_sequences([torch.from_numpy(rng.normal(size=(n, D))) for n in LENGTHS])
    x.requires_grad_(True)
    model(x, lengths).sum().backward()
    assert torch.isfinite(x.grad).all()
    assert (x.grad[1, LENGTHS[1] :] == 0).all() and (x.grad[0, : LENGTHS[0]] != 0).any()


def test_log_prob_matches_scipy():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(2, 5, D))
    means, var, cov = rng.normal(size=(S, D)), rng.uniform(0.5, 2, size=(S, D)), _spd(rng, S)
    diag, full = DiagonalGaussian(S, D, dtype=torch.float64), FullGaussian(S, D, dtype=torch.float64)
    diag.means.copy_(torch.from_numpy(means))
    diag.covars.copy_(torch.from_numpy(var))
    full.means.copy_(torch.from_numpy(means))
    full.covars.copy_(torch.from_numpy(cov))
    for s in range(S):
        np.testing.assert_allclose(
            diag.log_prob(torch.from_numpy(x))[..., s].numpy(),
            multivariate_normal(means[s], np.diag(var[s])).logpdf(x),
            rtol=1e-10,
        )
        np.testing.assert_allclose(
            full.log_prob(torch.from_numpy(x))[..., s].numpy(),
            multivariate_normal(means[s], cov[s]).logpdf(x),
            rtol=1e-10,
        )
    mix = GaussianMixture(S, M, D, "full", dtype=torch.float64)
    weights, mix_means, mix_cov = (
        rng.dirichlet(np.ones(M), size=S),
        rng.normal(size=(S, M, D)),
        _spd(rng, S, M),
    )
    mix.weights.copy_(torch.from_numpy(weights))
    mix.means.copy_(torch.from_numpy(mix_means))
    mix.covars.copy_(torch.from_numpy(mix_cov))
    dens = [
        np.log(
            sum(weights[s, m] * multivariate_normal(mix_means[s, m], mix_cov[s, m]).pdf(x) for m in range(M))
        )
        for s in range(S)
    ]
    np.testing.assert_allclose(mix.log_prob(torch.from_numpy(x)).numpy(), np.stack(dens, -1), rtol=1e-10)
    assert mix.component_log_prob(torch.from_numpy(x)).shape == (2, 5, S, M)


@pytest.mark.parametrize("emission", [DiagonalGaussian, FullGaussian])
def test_log_prob_over_many_frames_is_chunked_exactly_and_differentiable(emission):
    torch.manual_seed(0)
    module = emission(S, D, dtype=torch.float64)
    module.means.normal_()
    x = torch.randn(2, CHUNK + 7, D, dtype=torch.float64, requires_grad=True)
    whole = module.log_prob(x)
    pieces = torch.cat([module.log_prob(x[:, i : i + 100]) for i in range(0, x.shape[1], 100)], 1)
    torch.testing.assert_close(whole, pieces, rtol=1e-12, atol=1e-12)
    (grad_whole,) = torch.autograd.grad(whole.sum(), x)
    (grad_pieces,) = torch.autograd.grad(pieces.sum(), x)
    torch.testing.assert_close(grad_whole, grad_pieces, rtol=1e-12, atol=1e-12)


def test_mixture_init_from_few_frames_uses_the_global_mean():
    x = torch.tensor([[0.0, 1.0], [2.0, 3.0]], dtype=torch.float64)
    mix = GaussianMixture(1, 3, D, dtype=torch.float64)
    mix.init_global(x, generator=torch.Generator().manual_seed(0))
    centres = sorted(mix.means[0].tolist())
    assert centres == [[0.0, 1.0], [1.0, 2.0], [2.0, 3.0]]


def test_min_covar_floors_variances_and_eigenvalues():
    rng = np.random.default_rng(0)
    x = torch.from_numpy(np.stack([rng.normal(size=200), np.full(200, 3.0)], -1))  # second feature constant
    gamma = torch.ones(200, 1, dtype=torch.float64)
    diag, full = (
        DiagonalGaussian(1, D, min_covar=0.01, dtype=torch.float64),
        FullGaussian(1, D, min_covar=0.01, dtype=torch.float64),
    )
    diag.m_step(x, gamma)
    full.m_step(x, gamma)
    assert diag.covars[0, 1].item() == pytest.approx(0.01)
    assert diag.covars[0, 0].item() == pytest.approx(x[:, 0].var(correction=0).item())
    assert torch.linalg.eigvalsh(full.covars[0]).min().item() == pytest.approx(0.01)
    assert torch.isfinite(full.log_prob(x)).all()


def test_bad_arguments_raise_value_error():
    with pytest.raises(ValueError, match="emission must be"):
        GaussianHMM(3, 2, "tied")
    with pytest.raises(ValueError, match="n_components"):
        GaussianHMM(3, 2, "diag", n_components=2)
    with pytest.raises(ValueError, match="params"):
        GaussianHMM(3, 2, params="stx")
    with pytest.raises(ValueError, match="covariance"):
        GaussianMixture(3, 2, 2, covariance="spherical")
    with pytest.raises(ValueError, match="min_covar"):
        DiagonalGaussian(3, 2, min_covar=-1.0)
    with pytest.raises(ValueError, match=r"x must be \[\.\.\., D\]"):
        DiagonalGaussian(3, 2).log_prob(torch.zeros(4, 3))
    with pytest.raises(ValueError, match="gamma must be"):
        DiagonalGaussian(3, 2).statistics(torch.zeros(4, 2), torch.zeros(4, 2))
    singular = FullGaussian(1, 2)
    singular.covars.zero_()
    with pytest.raises(ValueError, match="positive definite"):
        singular.log_prob(torch.zeros(1, 2))
    with pytest.raises(ValueError, match="sequences must"):
        GaussianHMM(3, 2).score([torch.zeros(5, 2), torch.zeros(5, 3)])


@pytest.mark.parametrize("emission", ["diag", "full"])
def test_a_state_seen_by_almost_no_frame_keeps_its_parameters(emission):
    """Posterior mass of 1e-200 frames makes the moments rounding error; the M-step must not break."""
    from mmnet.models.hmm.emissions import DiagonalGaussian, FullGaussian

    torch.manual_seed(0)
    x = torch.randn(1, 50, 4, dtype=torch.float64) * 3 + 1
    model = (FullGaussian if emission == "full" else DiagonalGaussian)(2, 4, dtype=torch.float64)
    model.init_global(x[0])
    before = [t.clone() for t in (model.means, model.covars)]
    gamma = torch.zeros(1, 50, 2, dtype=torch.float64)
    gamma[..., 0] = 1.0
    gamma[0, 7, 1] = 1e-200
    model.m_step(x, gamma)
    assert torch.equal(model.means[1], before[0][1]) and torch.equal(model.covars[1], before[1][1])
    assert torch.allclose(model.means[0], x[0].mean(0))


def test_baum_welch_leaves_out_a_sequence_without_a_path_instead_of_breaking_the_model(caplog):
    """A chain 0 -> 1 -> 2 that must leave state 2 cannot emit 5 frames; 3 frames it can."""
    model = GaussianHMM(3, 2, emission="diag", dtype=torch.float64)
    model.init_left_to_right([torch.randn(30, 2, dtype=torch.float64)])
    ninf = float("-inf")
    model.log_trans.copy_(torch.tensor([[ninf, 0.0, ninf], [ninf, ninf, 0.0], [ninf, ninf, ninf]]))
    sequences = [torch.randn(5, 2, dtype=torch.float64), torch.randn(3, 2, dtype=torch.float64)]
    with caplog.at_level("WARNING"):
        total = model.em_step(sequences)
    assert np.isfinite(total) and "1 of 2 sequences have no finite path" in caplog.text
    assert torch.isfinite(model.log_start.exp()).all() and torch.isfinite(model.emission.means).all()
    assert torch.allclose(model.emission.means[0], sequences[1][0])
