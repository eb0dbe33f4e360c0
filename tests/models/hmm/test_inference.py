"""Batched log-space HMM inference against hmmlearn (float64, relative tolerance 1e-6) and brute force.

Models: a random ergodic one and a left-to-right one (zeros in the start and transition probabilities,
i.e. -inf in log space), diagonal-Gaussian emissions, four sequences of different lengths batched with
NaN padding (which must not leak anywhere).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from hmmlearn.hmm import GaussianHMM as ReferenceHMM

from mmnet.models.hmm import DiagonalGaussian, backward, forward, left_to_right, posteriors, viterbi

S, D = 4, 3
LENGTHS = [9, 14, 4, 11]
RTOL = 1e-6


def _model(kind: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    if kind == "ergodic":
        return rng.dirichlet(np.ones(S)), rng.dirichlet(np.ones(S), size=S)
    start, trans = left_to_right(S, 0.5, dtype=torch.float64)
    trans = trans.numpy().copy()
    stay = rng.uniform(0.3, 0.8, size=S - 1)
    trans[np.arange(S - 1), np.arange(S - 1)] = stay
    trans[np.arange(S - 1), np.arange(1, S)] = 1 - stay
    return start.numpy(), trans


@pytest.fixture(params=["ergodic", "left_to_right"])
def case(request) -> dict:
    """Model parameters, the hmmlearn reference, the sequences and our padded inputs."""
    rng = np.random.default_rng(7 if request.param == "ergodic" else 8)
    start, trans = _model(request.param, rng)
    means = rng.normal(scale=2.0, size=(S, D))
    covars = rng.uniform(0.5, 1.5, size=(S, D))
    reference = ReferenceHMM(S, covariance_type="diag", init_params="", params="", implementation="log")
    reference.startprob_, reference.transmat_ = start, trans
    reference.means_, reference.covars_ = means, covars
    sequences = [rng.normal(scale=2.0, size=(n, D)) for n in LENGTHS]

    emission = DiagonalGaussian(S, D, dtype=torch.float64)
    emission.means.copy_(torch.from_numpy(means))
    emission.covars.copy_(torch.from_numpy(covars))
    x = torch.full((len(LENGTHS), max(LENGTHS), D), float("nan"), dtype=torch.float64)
    for b, seq in enumerate(sequences):
        x[b, : len(seq)] = torch.from_numpy(seq)
    log_emission = emission.log_prob(x)  # NaN on padding
    with np.errstate(divide="ignore"):
        log_start, log_trans = torch.from_numpy(np.log(start)), torch.from_numpy(np.log(trans))
    return {
        "kind": request.param,
        "reference": reference,
        "sequences": sequences,
        "args": (log_start, log_trans, log_emission, torch.tensor(LENGTHS)),
    }


def test_forward_log_likelihood_matches_hmmlearn(case):
    log_alpha, log_likelihood = forward(*case["args"])
    expected = [case["reference"].score(seq) for seq in case["sequences"]]
    np.testing.assert_allclose(log_likelihood.numpy(), expected, rtol=RTOL)
    assert log_alpha.shape == (len(LENGTHS), max(LENGTHS), S)
    for b, n in enumerate(LENGTHS):
        assert torch.isneginf(log_alpha[b, n:]).all()
        assert not torch.isnan(log_alpha[b, :n]).any()


def test_viterbi_matches_hmmlearn(case):
    paths, scores = viterbi(*case["args"])
    for b, seq in enumerate(case["sequences"]):
        score, path = case["reference"].decode(seq, algorithm="viterbi")
        np.testing.assert_allclose(scores[b].item(), score, rtol=RTOL)
        np.testing.assert_array_equal(paths[b, : len(seq)].numpy(), path)
        assert (paths[b, len(seq) :] == -1).all()


def test_posteriors_match_hmmlearn(case):
    gamma, xi_sum, log_likelihood = posteriors(*case["args"])
    np.testing.assert_allclose(log_likelihood.numpy(), forward(*case["args"])[1].numpy(), rtol=1e-12)
    for b, seq in enumerate(case["sequences"]):
        np.testing.assert_allclose(
            gamma[b, : len(seq)].numpy(), case["reference"].predict_proba(seq), rtol=RTOL, atol=1e-10
        )
        assert (gamma[b, len(seq) :] == 0).all()
    np.testing.assert_allclose(xi_sum.sum((1, 2)).numpy(), np.array(LENGTHS) - 1.0, rtol=1e-10)
    if case["kind"] == "left_to_right":
        assert (xi_sum[:, case["args"][1] == float("-inf")] == 0).all()


def test_backward_is_consistent_with_forward(case):
    log_alpha, log_likelihood = forward(*case["args"])
    log_beta = backward(*case["args"])
    for b, n in enumerate(LENGTHS):
        assert (log_beta[b, n - 1] == 0).all()
        assert torch.isneginf(log_beta[b, n:]).all()
        joint = torch.logsumexp(log_alpha[b, :n] + log_beta[b, :n], dim=-1)
        np.testing.assert_allclose(joint.numpy(), np.full(n, log_likelihood[b].item()), rtol=1e-10)


def test_xi_sum_and_gamma_match_brute_force_enumeration():
    torch.manual_seed(0)
    states, frames = 3, 4
    log_start = torch.randn(states, dtype=torch.float64).log_softmax(0)
    log_trans = torch.randn(states, states, dtype=torch.float64).log_softmax(1)
    log_trans[0, 2] = float("-inf")
    log_emission = torch.randn(1, frames, states, dtype=torch.float64)
    joint = {}
    for path in itertools.product(range(states), repeat=frames):
        score = log_start[path[0]] + sum(log_trans[a, b] for a, b in itertools.pairwise(path))
        joint[path] = score + sum(log_emission[0, t, s] for t, s in enumerate(path))
    log_likelihood = torch.logsumexp(torch.stack(list(joint.values())), 0)
    gamma_ref = torch.zeros(frames, states, dtype=torch.float64)
    xi_ref = torch.zeros(states, states, dtype=torch.float64)
    for path, score in joint.items():
        weight = (score - log_likelihood).exp()
        for t, s in enumerate(path):
            gamma_ref[t, s] += weight
        for a, b in itertools.pairwise(path):
            xi_ref[a, b] += weight
    gamma, xi_sum, ll = posteriors(log_start, log_trans, log_emission)
    torch.testing.assert_close(ll[0], log_likelihood, rtol=1e-12, atol=0)
    torch.testing.assert_close(gamma[0], gamma_ref, rtol=1e-10, atol=1e-14)
    torch.testing.assert_close(xi_sum[0], xi_ref, rtol=1e-10, atol=1e-14)
    best = max(joint, key=lambda p: joint[p])
    paths, scores = viterbi(log_start, log_trans, log_emission)
    assert paths[0].tolist() == list(best)
    torch.testing.assert_close(scores[0], joint[best], rtol=1e-12, atol=0)


def test_padding_invariance(case):
    log_start, log_trans, log_emission, lengths = case["args"]
    batch_alpha, batch_ll = forward(*case["args"])
    batch_gamma, batch_xi, _ = posteriors(*case["args"])
    batch_beta = backward(*case["args"])
    batch_paths, batch_scores = viterbi(*case["args"])
    for b, n in enumerate(LENGTHS):
        alone = (log_start, log_trans, log_emission[b : b + 1, :n].clone())
        alpha, ll = forward(*alone)
        gamma, xi, _ = posteriors(*alone)
        paths, scores = viterbi(*alone)
        torch.testing.assert_close(batch_alpha[b, :n], alpha[0], rtol=1e-12, atol=0)
        torch.testing.assert_close(batch_ll[b], ll[0], rtol=1e-12, atol=0)
        torch.testing.assert_close(batch_gamma[b, :n], gamma[0], rtol=1e-12, atol=1e-15)
        torch.testing.assert_close(batch_xi[b], xi[0], rtol=1e-12, atol=1e-15)
        torch.testing.assert_close(batch_beta[b, :n], backward(*alone)[0], rtol=1e-12, atol=0)
        assert torch.equal(batch_paths[b, :n], paths[0])
        torch.testing.assert_close(batch_scores[b], scores[0], rtol=1e-12, atol=0)


def test_gradient_of_log_likelihood_is_the_posterior(case):
    log_start, log_trans, log_emission, lengths = (a.clone() for a in case["args"])
    for t in (log_start, log_trans, log_emission):
        t.requires_grad_(True)
    _, log_likelihood = forward(log_start, log_trans, log_emission, lengths)
    log_likelihood.sum().backward()
    gamma, xi_sum, _ = posteriors(*case["args"])
    for grad in (log_start.grad, log_trans.grad, log_emission.grad):
        assert torch.isfinite(grad).all()
    torch.testing.assert_close(log_emission.grad, gamma, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(log_trans.grad, xi_sum.sum(0), rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(log_start.grad, gamma[:, 0].sum(0), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("kind", ["ergodic", "left_to_right"])
def test_gradcheck_through_both_outputs(kind):
    rng = np.random.default_rng(3)
    start, trans = _model(kind, rng)
    with np.errstate(divide="ignore"):
        log_start = torch.from_numpy(np.log(start)).requires_grad_(True)
        log_trans = torch.from_numpy(np.log(trans)).requires_grad_(True)
    log_emission = torch.randn(3, 5, S, dtype=torch.float64, requires_grad=True)
    lengths = torch.tensor([5, 2, 4])
    weights = torch.randn(3, 5, S, dtype=torch.float64)

    def loss(ls, lt, le):
        log_alpha, log_likelihood = forward(ls, lt, le, lengths)
        return (log_alpha.where(torch.isfinite(log_alpha), 0.0) * weights).sum(), log_likelihood

    assert torch.autograd.gradcheck(loss, (log_start, log_trans, log_emission))


def test_sequence_without_path_gives_minus_inf_and_no_nan():
    log_start, log_trans = (t.log() for t in left_to_right(3, dtype=torch.float64))
    log_emission = torch.randn(2, 6, 3, dtype=torch.float64, requires_grad=True)
    blocked = torch.zeros(2, 6, 3, dtype=torch.float64)
    blocked[1, 2] = float("-inf")  # sequence 1 can be in no state at frame 2
    _, log_likelihood = forward(log_start, log_trans, log_emission + blocked)
    assert torch.isfinite(log_likelihood[0]) and torch.isneginf(log_likelihood[1])
    log_likelihood[0].backward()
    assert torch.isfinite(log_emission.grad).all() and (log_emission.grad[1] == 0).all()
    gamma, xi_sum, _ = posteriors(log_start, log_trans, (log_emission + blocked).detach())
    assert (gamma[1] == 0).all() and (xi_sum[1] == 0).all() and not torch.isnan(gamma).any()
    _, scores = viterbi(log_start, log_trans, (log_emission + blocked).detach())
    assert torch.isfinite(scores[0]) and torch.isneginf(scores[1])


def test_float32_agrees_with_float64(case):
    ll64 = forward(*case["args"])[1]
    args32 = [a.float() if a.is_floating_point() else a for a in case["args"]]
    ll32 = forward(*args32)[1]
    assert ll32.dtype == torch.float32
    torch.testing.assert_close(ll32.double(), ll64, rtol=1e-5, atol=0)
    gamma32 = posteriors(*args32)[0]
    torch.testing.assert_close(gamma32.double(), posteriors(*case["args"])[0], rtol=0, atol=1e-4)
    assert torch.equal(viterbi(*args32)[0], viterbi(*case["args"])[0])


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_matches_cpu(case):
    cuda = [a.cuda() for a in case["args"]]
    for fn in (forward, backward, posteriors, viterbi):
        cpu_out, gpu_out = fn(*case["args"]), fn(*cuda)
        for a, b in zip(
            cpu_out if isinstance(cpu_out, tuple) else (cpu_out,),
            gpu_out if isinstance(gpu_out, tuple) else (gpu_out,),
            strict=True,
        ):
            assert b.device.type == "cuda"
            torch.testing.assert_close(b.cpu(), a, rtol=1e-10, atol=1e-12)


def test_bad_arguments_raise_value_error():
    ls, lt = torch.zeros(3, dtype=torch.float64), torch.zeros(3, 3, dtype=torch.float64)
    le = torch.zeros(2, 5, 3, dtype=torch.float64)
    with pytest.raises(ValueError, match="log_emission must be"):
        forward(ls, lt, le[0])
    with pytest.raises(ValueError, match="log_start"):
        forward(torch.zeros(4, dtype=torch.float64), lt, le)
    with pytest.raises(ValueError, match="log_trans"):
        viterbi(ls, torch.zeros(3, 4, dtype=torch.float64), le)
    with pytest.raises(ValueError, match="must match"):
        posteriors(ls.float(), lt, le)
    with pytest.raises(ValueError, match="lengths must lie"):
        backward(ls, lt, le, torch.tensor([0, 5]))
    with pytest.raises(ValueError, match="lengths must lie"):
        forward(ls, lt, le, torch.tensor([6, 5]))
    with pytest.raises(ValueError, match="integer tensor"):
        forward(ls, lt, le, torch.tensor([5.0, 5.0]))
