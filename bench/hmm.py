"""Batched HMM inference (mmnet.models.hmm) against hmmlearn and pomegranate on one model and data set.

The model is the paper's continuous-recognition network: a free loop of ``--labels`` x
``--states-per-label`` left-to-right states (7 x 3 = 21 by default, exit probability 0.5 spread over
every first state) with one diagonal Gaussian per state over ``--dim`` features (random means ~ N(0, 1),
variances ~ U(0.5, 2)); the data are ``--sequences`` x ``--frames`` frames ~ N(0, 1.5^2), all of one
length (pomegranate's DenseHMM takes one ``[B, T, D]`` tensor). Every contender gets the same parameters
and frames, already on its device, and every timing includes the emission log-densities computed from
the frames (each library does that internally in ``score``/``log_probability``/``decode``/``viterbi``):

- mmnet: ``DiagonalGaussian.log_prob`` + :func:`forward` (log-likelihood) or :func:`viterbi` (paths and
  scores), the whole batch at once, float64 and float32;
- hmmlearn ``GaussianHMM`` (float64, ``implementation="log"``): ``score(x_i)`` and
  ``decode(x_i, algorithm="viterbi")`` looped over the sequences;
- pomegranate 1.x ``DenseHMM`` (float32, ends = 1 so that no end probability enters):
  ``log_probability(X)`` and ``viterbi(X)`` (its ``predict`` is posterior decoding, not Viterbi), on the
  whole batch.

The figure is the median of ``--repeats`` timed runs after ``--warmup`` untimed ones, with torch (and, via
threadpoolctl, numpy's BLAS) limited to ``--threads`` threads. The run also checks that the
log-likelihoods and Viterbi scores agree with hmmlearn's and how many Viterbi frames match.

    python bench/hmm.py [--sequences 256] [--frames 500] [--dim 39] [--device cpu|cuda] [--threads 1]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from contextlib import nullcontext

import numpy as np
import torch
from hmmlearn.hmm import GaussianHMM
from pomegranate.distributions import Normal
from pomegranate.hmm import DenseHMM
from threadpoolctl import threadpool_limits

from mmnet.models.hmm import DiagonalGaussian, forward, free_loop, viterbi

OURS = "mmnet (batched)"
HMMLEARN = ("hmmlearn (loop)", "float64")
POMEGRANATE = ("pomegranate DenseHMM", "float32")
TASKS = ("forward", "viterbi")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sequences", type=int, default=256, help="sequences in the batch")
    parser.add_argument("--frames", type=int, default=500, help="frames per sequence")
    parser.add_argument("--dim", type=int, default=39, help="features per frame")
    parser.add_argument("--labels", type=int, default=7, help="labels in the free loop")
    parser.add_argument("--states-per-label", type=int, default=3, help="left-to-right states per label")
    parser.add_argument("--device", choices=["cpu", "cuda"], default="cpu", help="for mmnet and pomegranate")
    parser.add_argument("--threads", type=int, default=1, help="CPU threads (0: the libraries' defaults)")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs; the median is reported")
    parser.add_argument("--warmup", type=int, default=1, help="untimed runs first")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    for name in ("sequences", "frames", "dim", "labels", "states_per_label", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.warmup < 0 or args.threads < 0:
        parser.error("--warmup and --threads must be >= 0")
    if args.device == "cuda" and not torch.cuda.is_available():
        parser.error("--device cuda: no CUDA device is available")
    return args


def timed(fn: Callable[[], object], device: torch.device) -> tuple[float, object]:
    """Seconds of one ``fn()`` call (synchronised on CUDA) and its result."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    start = time.perf_counter()
    result = fn()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return time.perf_counter() - start, result


def build(args, device: torch.device) -> dict:
    """The free-loop model, the state Gaussians and the frames, float64 on the CPU; ``device`` is kept."""
    gen = torch.Generator().manual_seed(args.seed)
    loop = free_loop(args.labels, args.states_per_label)
    n = loop.n_states
    means = torch.randn(n, args.dim, generator=gen, dtype=torch.float64)
    covars = 0.5 + 1.5 * torch.rand(n, args.dim, generator=gen, dtype=torch.float64)
    x = 1.5 * torch.randn(args.sequences, args.frames, args.dim, generator=gen, dtype=torch.float64)
    return {"loop": loop, "means": means, "covars": covars, "x": x, "device": device}


def ours(setup: dict, dtype: torch.dtype) -> tuple[Callable, Callable]:
    """mmnet's (log-likelihoods, (paths, scores)) closures on the whole batch, in ``dtype``."""
    device = setup["device"]
    loop = setup["loop"].to(dtype, device)
    emission = DiagonalGaussian(loop.n_states, setup["x"].shape[-1], dtype=dtype, device=device)
    emission.means.copy_(setup["means"])
    emission.covars.copy_(setup["covars"])
    x = setup["x"].to(device=device, dtype=dtype)

    def log_likelihood():
        return forward(loop.log_start, loop.log_trans, emission.log_prob(x))[1]

    def best_paths():
        return viterbi(loop.log_start, loop.log_trans, emission.log_prob(x))

    return log_likelihood, best_paths


def hmmlearn_model(setup: dict) -> tuple[Callable, Callable]:
    """hmmlearn's closures, one ``score``/``decode`` call per sequence (float64, CPU)."""
    loop = setup["loop"]
    model = GaussianHMM(
        loop.n_states, covariance_type="diag", init_params="", params="", implementation="log"
    )
    model.startprob_ = loop.log_start.exp().numpy()
    model.transmat_ = loop.log_trans.exp().numpy()
    model.means_ = setup["means"].numpy()
    model.covars_ = setup["covars"].numpy()
    sequences = list(setup["x"].numpy())

    def log_likelihood():
        return np.array([model.score(seq) for seq in sequences])

    def best_paths():
        decoded = [model.decode(seq, algorithm="viterbi") for seq in sequences]
        return np.stack([path for _, path in decoded]), np.array([score for score, _ in decoded])

    return log_likelihood, best_paths


def pomegranate_model(setup: dict) -> tuple[Callable, Callable]:
    """pomegranate's closures on the whole batch (float32), ``viterbi`` returning paths only."""
    loop, device = setup["loop"], setup["device"]
    states = [
        Normal(m.float(), c.float(), covariance_type="diag", check_data=False)
        for m, c in zip(setup["means"], setup["covars"], strict=True)
    ]
    model = DenseHMM(
        states,
        edges=loop.log_trans.exp().float(),
        starts=loop.log_start.exp().float(),
        ends=torch.ones(loop.n_states),
        check_data=False,
    ).to(device)
    x = setup["x"].to(device=device, dtype=torch.float32)

    def log_likelihood():
        with torch.no_grad():
            return model.log_probability(x)

    def best_paths():
        with torch.no_grad():
            return model.viterbi(x)

    return log_likelihood, best_paths


def relative(a, b) -> float:
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return float(np.max(np.abs(a - b) / np.abs(b)))


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    device = torch.device(args.device)
    if args.threads:  # after the imports: importing pomegranate (numba, via apricot) resets torch's count
        torch.set_num_threads(args.threads)
    limits = threadpool_limits(args.threads) if args.threads else nullcontext()
    setup = build(args, device)
    contenders = {
        (OURS, "float64"): (lambda: ours(setup, torch.float64), device),
        (OURS, "float32"): (lambda: ours(setup, torch.float32), device),
        HMMLEARN: (lambda: hmmlearn_model(setup), torch.device("cpu")),
        POMEGRANATE: (lambda: pomegranate_model(setup), device),
    }
    fns = {key: dict(zip(TASKS, make(), strict=True)) for key, (make, _) in contenders.items()}
    times = {(key, task): [] for key in contenders for task in TASKS}
    results = {}
    with limits:  # round-robin, so that every contender sees the same (shared, noisy) machine
        for i in range(args.warmup + args.repeats):
            for key, (_, where) in contenders.items():
                for task in TASKS:
                    seconds, results[key, task] = timed(fns[key][task], where)
                    if i >= args.warmup:
                        times[key, task].append(seconds)
    timings = {
        key: {"device": where.type, **{task: statistics.median(times[key, task]) for task in TASKS}}
        for key, (_, where) in contenders.items()
    }
    report(args, setup, timings, results)


def report(args, setup: dict, timings: dict, results: dict) -> None:
    """Print the timing table, the agreement with hmmlearn and the issue's targets."""
    device = setup["device"]
    where = (
        torch.cuda.get_device_name(device) if device.type == "cuda" else f"{torch.get_num_threads()} threads"
    )
    print(f"\nmmnet/pomegranate on {device.type} ({where}); hmmlearn on cpu; torch {torch.__version__}")
    print(
        f"{args.sequences} sequences x {args.frames} frames x {args.dim} dims; free loop of {args.labels} x "
        f"{args.states_per_label} = {setup['loop'].n_states} states, diagonal Gaussians; emission "
        f"log-densities included; median of {args.repeats} after {args.warmup} warm-up"
    )
    ref, pom = timings[HMMLEARN], timings[POMEGRANATE]
    header = ("task", "implementation", "dtype", "device", "median ms", "hmmlearn/this", "pomegranate/this")
    print("{:<8} {:<21} {:<8} {:<6} {:>10} {:>14} {:>17}".format(*header))
    for task in TASKS:
        for (name, dtype), t in timings.items():
            ms, vs_ref, vs_pom = t[task] * 1e3, ref[task] / t[task], pom[task] / t[task]
            row = f"{task:<8} {name:<21} {dtype:<8} {t['device']:<6} {ms:>10.1f}"
            print(f"{row} {vs_ref:>13.1f}x {vs_pom:>16.2f}x")

    ll_ref, (paths_ref, scores_ref) = results[HMMLEARN, "forward"], results[HMMLEARN, "viterbi"]
    print("\nagreement with hmmlearn (max relative difference; share of Viterbi frames equal):")
    for key in timings:
        if key == HMMLEARN:
            continue
        ll, best = results[key, "forward"], results[key, "viterbi"]
        line = f"  {key[0]} {key[1]}: log-likelihood {relative(ll.double().cpu(), ll_ref):.1e}"
        paths = best[0] if isinstance(best, tuple) else best  # pomegranate's viterbi returns paths only
        if isinstance(best, tuple):
            line += f", Viterbi score {relative(best[1].double().cpu(), scores_ref):.1e}"
        print(f"{line}, Viterbi frames {float((paths.cpu().numpy() == paths_ref).mean()):.2%}")

    f64, f32 = timings[OURS, "float64"], timings[OURS, "float32"]
    checks = [
        ("forward float64 >= 10x hmmlearn", ref["forward"] / f64["forward"], 10.0),
        ("forward float32 faster than pomegranate", pom["forward"] / f32["forward"], 1.0),
        ("Viterbi float64 >= 5x hmmlearn", ref["viterbi"] / f64["viterbi"], 5.0),
        ("Viterbi float32 >= 5x hmmlearn", ref["viterbi"] / f32["viterbi"], 5.0),
    ]
    print("\ntargets:")
    for what, ratio, goal in checks:
        print(f"  {what}: {ratio:.2f}x, {'met' if ratio >= goal else 'NOT met'}")


if __name__ == "__main__":
    main()
