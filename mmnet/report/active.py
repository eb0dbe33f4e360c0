"""Which behavior next: exploring an object behavior by behavior, simulated on recorded predictions.

Paper 002 concludes that a robot should "purposefully select relevant actions". Given, for each explored
object execution, every behavior's class probabilities, this module replays exploration: the posterior
over categories starts uniform and after each behavior is multiplied by that behavior's (calibrated)
probabilities, the report's behavior combination done one behavior at a time. Strategies choose the order:

- ``fixed``: the paper's behavior order; ``random``: random orders (mean and spread over many);
- ``greedy``: the behavior whose observation is expected to lower the posterior's entropy most (expected
  information gain). A behavior's observation model is the set of its calibrated probability vectors on
  the validation objects of each category, so the expectation is over the current posterior's categories
  and those vectors; no test example informs it;
- ``cost``: the same gain per second of interaction;
- ``oracle``: for each budget, the best fixed subset of behaviors found on the test examples themselves,
  an upper bound for fixed subsets and labelled as such.

The probabilities are calibrated before they are multiplied (`CALIBRATIONS`): not at all, by a
temperature per behavior fitted alone, or by temperatures fitted on the product of all behaviors, which
counts behaviors that err together (the same object) once rather than as independent evidence.

A stopping rule ends an adaptive exploration once the top posterior reaches a threshold, chosen on the
validation objects. Everything is dataset-free: arrays in, curves out.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize, minimize_scalar

from mmnet.report.combine import LOG_FLOOR

FLOOR = LOG_FLOOR
"""Smallest probability used in logs and products (the behavior combination's)."""


@dataclass(frozen=True)
class Observations:
    """Every behavior's class probabilities for the same examples (object executions).

    Attributes:
        probs: ``[N, B, C]`` each behavior's probabilities of each example.
        labels: ``[N]`` true classes.
        behaviors: the ``B`` behavior names.
        costs_s: ``[B]`` seconds each behavior takes.
    """

    probs: np.ndarray
    labels: np.ndarray
    behaviors: tuple[str, ...]
    costs_s: np.ndarray

    def __post_init__(self) -> None:
        n, b, _ = self.probs.shape
        if self.labels.shape != (n,) or len(self.behaviors) != b or self.costs_s.shape != (b,):
            raise ValueError(
                f"probs [N, B, C] = {list(self.probs.shape)} disagrees with labels "
                f"{list(self.labels.shape)}, {len(self.behaviors)} behaviors or costs "
                f"{list(self.costs_s.shape)}"
            )

    def tempered(self, temperatures: np.ndarray) -> Observations:
        """Each behavior's probabilities raised to ``1 / T_b`` and renormalised (temperature scaling)."""
        logits = np.log(np.maximum(self.probs, FLOOR)) / np.asarray(temperatures)[None, :, None]
        return Observations(_softmax(logits), self.labels, self.behaviors, self.costs_s)


def _softmax(logits: np.ndarray) -> np.ndarray:
    z = np.exp(logits - logits.max(axis=-1, keepdims=True))
    return z / z.sum(axis=-1, keepdims=True)


def entropy(p: np.ndarray) -> np.ndarray:
    """Shannon entropy (nats) over the last axis."""
    return -(p * np.log(np.maximum(p, FLOOR))).sum(axis=-1)


def product_nll(obs: Observations) -> float:
    """Mean negative log-likelihood of the labels under the normalised product of all behaviors."""
    log_p = np.log(np.maximum(obs.probs, FLOOR)).sum(axis=1)
    log_p -= np.logaddexp.reduce(log_p, axis=1, keepdims=True)
    return float(-log_p[np.arange(len(obs.labels)), obs.labels].mean())


def fit_temperature(probs: np.ndarray, labels: np.ndarray) -> float:
    """The temperature ``T`` in [0.05, 20] that minimises the negative log-likelihood of ``labels`` under
    ``probs ** (1 / T)`` renormalised (Guo et al. 2017's temperature scaling, on probabilities)."""
    log_p = np.log(np.maximum(probs, FLOOR))

    def nll(log_t: float) -> float:
        tempered = _softmax(log_p / np.exp(log_t))
        return float(-np.log(np.maximum(tempered[np.arange(len(labels)), labels], FLOOR)).mean())

    return float(np.exp(minimize_scalar(nll, bounds=(np.log(0.05), np.log(20.0)), method="bounded").x))


def fit_pool_temperatures(probs: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """``[B]`` temperatures in [0.05, 20], fitted jointly: they minimise the negative log-likelihood of
    ``labels`` under the normalised product of every behavior's ``probs ** (1 / T_b)`` (a logarithmic
    opinion pool with weights ``1 / T_b``). Temperatures fitted one behavior at a time calibrate each
    behavior alone and count behaviors whose errors coincide (the same object) as independent evidence;
    these calibrate the product.

    Args:
        probs: ``[N, B, C]``; labels: ``[N]``.
    """
    log_p = np.log(np.maximum(probs, FLOOR))
    rows = np.arange(len(labels))
    own = log_p[rows, :, labels]  # [N, B]: each behavior's log-probability of the true class

    def nll_and_gradient(weights: np.ndarray) -> tuple[float, np.ndarray]:
        pooled = np.einsum("nbc,b->nc", log_p, weights)
        log_z = np.logaddexp.reduce(pooled, axis=1)
        posterior = np.exp(pooled - log_z[:, None])
        nll = float((log_z - pooled[rows, labels]).mean())
        gradient = (np.einsum("nc,nbc->nb", posterior, log_p) - own).mean(axis=0)
        return nll, gradient

    start = np.array([1.0 / fit_temperature(probs[:, b], labels) for b in range(probs.shape[1])])
    bounds = [(1.0 / 20.0, 1.0 / 0.05)] * probs.shape[1]
    fitted = minimize(nll_and_gradient, start, jac=True, bounds=bounds, method="L-BFGS-B")
    return 1.0 / fitted.x


CALIBRATIONS = ("none", "temperature", "pooled")
"""How each behavior's probabilities are tempered before they are multiplied: not at all, by a temperature
fitted on that behavior alone (`fit_temperature`), or by temperatures fitted on the product
(`fit_pool_temperatures`)."""


def calibration_temperatures(calibration: str, obs: Observations) -> np.ndarray:
    """``[B]`` the temperatures of ``calibration`` (one of `CALIBRATIONS`) fitted on ``obs``."""
    if calibration == "none":
        return np.ones(len(obs.behaviors))
    if calibration == "temperature":
        return np.array([fit_temperature(obs.probs[:, b], obs.labels) for b in range(len(obs.behaviors))])
    if calibration == "pooled":
        return fit_pool_temperatures(obs.probs, obs.labels)
    raise ValueError(f"calibration must be one of {CALIBRATIONS}, got {calibration!r}")


def expected_entropy(posterior: np.ndarray, vectors: np.ndarray, vector_labels: np.ndarray) -> np.ndarray:
    """Expected entropy of each posterior after one more observation of a behavior.

    The observation of an example of class ``y`` is drawn uniformly from the behavior's validation
    probability vectors of class ``y``; the posterior after it is ``posterior * vector``, renormalised.
    Classes with no validation vector are left out and the posterior's other classes reweighted.

    Args:
        posterior: ``[N, C]``.
        vectors: ``[M, C]`` the behavior's validation probability vectors.
        vector_labels: ``[M]`` their true classes.

    Returns:
        ``[N]`` expected entropy (nats).
    """
    n_classes = posterior.shape[1]
    counts = np.bincount(vector_labels, minlength=n_classes).astype(np.float64)
    weights = posterior[:, vector_labels] / counts[vector_labels]  # [N, M]: P(y_m) / n_{y_m}
    weights /= np.maximum(weights.sum(axis=1, keepdims=True), FLOOR)
    after = posterior[:, None, :] * vectors[None, :, :]  # [N, M, C]
    after /= np.maximum(after.sum(axis=-1, keepdims=True), FLOOR)
    return (weights * entropy(after)).sum(axis=1)


def confusion_channel(model: Observations, prior: float = 5.0) -> np.ndarray:
    """``[B, C, C]`` each behavior's observation model as a channel ``p(top class o | class y)``: its
    validation confusion counts, each row shrunk toward the behavior's pooled accuracy with ``prior``
    pseudo-observations (right with the pooled accuracy, wrong uniformly otherwise), so that a class seen
    on one validation object does not make a behavior look perfect or useless for it."""
    n, b, c = model.probs.shape
    channels = np.zeros((b, c, c))
    top = model.probs.argmax(axis=2)  # [N, B]
    for k in range(b):
        counts = np.zeros((c, c))
        np.add.at(counts, (model.labels, top[:, k]), 1.0)
        pooled = np.trace(counts) / max(counts.sum(), 1.0)
        smooth = np.full((c, c), (1.0 - pooled) / max(c - 1, 1))
        np.fill_diagonal(smooth, pooled)
        channels[k] = (counts + prior * smooth) / (counts.sum(axis=1, keepdims=True) + prior)
    return channels


def expected_entropy_channel(posterior: np.ndarray, channel: np.ndarray) -> np.ndarray:
    """`expected_entropy` for an observation that is the behavior's top class ``o``, drawn from
    ``channel`` ``[C, C]`` (``p(o | y)``), the posterior after it ``posterior * channel[:, o]``."""
    p_o = posterior @ channel  # [N, O]
    after = posterior[:, None, :] * channel.T[None, :, :]  # [N, O, C]
    after /= np.maximum(after.sum(axis=-1, keepdims=True), FLOOR)
    return (p_o * entropy(after)).sum(axis=1)


OBSERVATION_MODELS = ("vectors", "confusion")
"""How a behavior's next observation is modelled for the information gain: its validation probability
vectors of each class (`expected_entropy`), or its shrunk validation confusion (`confusion_channel`)."""


@dataclass(frozen=True)
class Exploration:
    """One strategy's exploration of every example.

    Attributes:
        orders: ``[N, B]`` the behaviors performed, in order (indices into the behaviors).
        correct: ``[N, B]`` whether the top posterior class is right after ``k + 1`` behaviors.
        seconds: ``[N, B]`` the interaction time after ``k + 1`` behaviors.
        top: ``[N, B]`` the top posterior probability after ``k + 1`` behaviors.
    """

    orders: np.ndarray
    correct: np.ndarray
    seconds: np.ndarray
    top: np.ndarray

    @property
    def accuracy(self) -> np.ndarray:
        """``[B]`` accuracy after 1..B behaviors."""
        return self.correct.mean(axis=0)

    @property
    def mean_seconds(self) -> np.ndarray:
        """``[B]`` mean interaction time after 1..B behaviors."""
        return self.seconds.mean(axis=0)


def _explore(obs: Observations, choose) -> Exploration:
    """Run ``choose(posterior [N, C], remaining [N, B] bool) -> [N]`` behavior indices step by step."""
    n, b, c = obs.probs.shape
    log_post = np.full((n, c), -np.log(c))
    remaining = np.ones((n, b), dtype=bool)
    rows = np.arange(n)
    orders = np.zeros((n, b), dtype=np.int64)
    correct = np.zeros((n, b), dtype=bool)
    seconds = np.zeros((n, b))
    top = np.zeros((n, b))
    for k in range(b):
        posterior = _softmax(log_post)
        chosen = choose(posterior, remaining)
        if not remaining[rows, chosen].all():
            raise AssertionError("a strategy chose a behavior it had already performed")
        remaining[rows, chosen] = False
        log_post = log_post + np.log(np.maximum(obs.probs[rows, chosen], FLOOR))
        posterior = _softmax(log_post)
        orders[:, k] = chosen
        correct[:, k] = posterior.argmax(axis=1) == obs.labels
        seconds[:, k] = (seconds[:, k - 1] if k else 0.0) + obs.costs_s[chosen]
        top[:, k] = posterior.max(axis=1)
    return Exploration(orders, correct, seconds, top)


def fixed_order(obs: Observations, order: Sequence[int]) -> Exploration:
    """Every example explored in the same ``order`` of behavior indices."""
    order = list(order)
    if sorted(order) != list(range(len(obs.behaviors))):
        raise ValueError(f"order must be a permutation of 0..{len(obs.behaviors) - 1}, got {order}")

    def choose(posterior, remaining):
        k = len(obs.behaviors) - int(remaining[0].sum())
        return np.full(len(posterior), order[k])

    return _explore(obs, choose)


def random_orders(obs: Observations, n_orders: int = 100, seed: int = 0) -> list[Exploration]:
    """``n_orders`` random orders (one permutation per order, shared by every example)."""
    rng = np.random.default_rng(seed)
    return [fixed_order(obs, rng.permutation(len(obs.behaviors))) for _ in range(n_orders)]


def greedy(
    obs: Observations, model: Observations, per_second: bool = False, observation: str = "vectors"
) -> Exploration:
    """Adaptive exploration by expected information gain, each behavior's observation model taken from
    ``model`` (the validation examples' calibrated probabilities) as ``observation`` says (one of
    `OBSERVATION_MODELS`); ``per_second`` divides the gain by the behavior's duration. Ties go to the
    paper's order (the lower index)."""
    if observation not in OBSERVATION_MODELS:
        raise ValueError(f"observation must be one of {OBSERVATION_MODELS}, got {observation!r}")
    costs = obs.costs_s if per_second else np.ones(len(obs.behaviors))
    channels = confusion_channel(model) if observation == "confusion" else None

    def choose(posterior, remaining):
        gain = np.full(remaining.shape, -np.inf)
        now = entropy(posterior)
        for b in range(len(obs.behaviors)):
            if remaining[:, b].any():
                if channels is None:
                    after = expected_entropy(posterior, model.probs[:, b], model.labels)
                else:
                    after = expected_entropy_channel(posterior, channels[b])
                gain[:, b] = np.where(remaining[:, b], (now - after) / costs[b], -np.inf)
        return gain.argmax(axis=1)

    return _explore(obs, choose)


def best_subsets(obs: Observations) -> tuple[np.ndarray, np.ndarray, list[tuple[int, ...]]]:
    """The oracle: for each size ``k`` the subset of behaviors whose product is most accurate on ``obs``
    itself (ties: the first in lexicographic order).

    Returns:
        ``[B]`` accuracy and ``[B]`` seconds of the best subset of each size, and the subsets.
    """
    log_p = np.log(np.maximum(obs.probs, FLOOR))
    accuracy, seconds, subsets = [], [], []
    for k in range(1, len(obs.behaviors) + 1):
        best = max(
            itertools.combinations(range(len(obs.behaviors)), k),
            key=lambda s: (log_p[:, list(s)].sum(axis=1).argmax(axis=1) == obs.labels).mean(),
        )
        accuracy.append((log_p[:, list(best)].sum(axis=1).argmax(axis=1) == obs.labels).mean())
        seconds.append(obs.costs_s[list(best)].sum())
        subsets.append(best)
    return np.array(accuracy), np.array(seconds), subsets


@dataclass(frozen=True)
class Stopped:
    """An adaptive exploration ended by the stopping rule.

    Attributes:
        threshold: the top posterior probability at which it stops.
        used: ``[N]`` behaviors performed.
        correct: ``[N]`` whether the class at the stop is right.
        seconds: ``[N]`` the interaction time at the stop.
    """

    threshold: float
    used: np.ndarray
    correct: np.ndarray
    seconds: np.ndarray


def stop_at(exploration: Exploration, threshold: float) -> Stopped:
    """Stop each example after the first behavior whose posterior's top probability reaches
    ``threshold`` (after every behavior when none does)."""
    reached = exploration.top >= threshold
    last = exploration.top.shape[1] - 1
    stop = np.where(reached.any(axis=1), reached.argmax(axis=1), last)
    rows = np.arange(len(stop))
    return Stopped(
        float(threshold), stop + 1, exploration.correct[rows, stop], exploration.seconds[rows, stop]
    )


THRESHOLDS = tuple(np.round(np.concatenate([np.arange(0.3, 0.95, 0.05), [0.95, 0.97, 0.98, 0.99, 0.995]]), 3))
"""The stopping thresholds tried on the validation objects."""


def choose_threshold(validation: Exploration, tolerance: float = 0.01) -> float:
    """The lowest threshold whose accuracy on the validation exploration is within ``tolerance`` of the
    best threshold's.

    Not "within ``tolerance`` of performing every behavior": on the synthetic data's validation objects
    accuracy peaks after 4-5 behaviors and falls after (80% with all 10 against 89% at the peak, the
    product of correlated behaviors growing overconfident), so that rule stopped after one behavior or two.
    """
    accuracy = [stop_at(validation, t).correct.mean() for t in THRESHOLDS]
    best = max(accuracy)
    return float(next(t for t, a in zip(THRESHOLDS, accuracy, strict=True) if a >= best - tolerance))
