"""Active behavior selection: the expected information gain against a brute-force sum, a behavior that is
always right chosen first, the stopping rule's threshold, the oracle's bound, temperature scaling, and the
whole exploration equal to the report's behavior combination."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from mmnet.report.active import (
    THRESHOLDS,
    Observations,
    best_subsets,
    choose_threshold,
    confusion_channel,
    entropy,
    expected_entropy,
    expected_entropy_channel,
    fit_pool_temperatures,
    fit_temperature,
    fixed_order,
    greedy,
    product_nll,
    random_orders,
    stop_at,
)
from mmnet.report.combine import combine_behaviors


def _dirichlet(rng, n, c, alpha=1.0):
    return rng.dirichlet(np.full(c, alpha), size=n)


def _noisy(rng, labels, c, strength):
    """Probability vectors that put ``strength`` more log-mass on the true class than on the others."""
    logits = rng.normal(size=(len(labels), c))
    logits[np.arange(len(labels)), labels] += strength
    z = np.exp(logits - logits.max(axis=1, keepdims=True))
    return z / z.sum(axis=1, keepdims=True)


def _observations(rng, n, c, strengths, costs=None) -> Observations:
    labels = rng.integers(0, c, size=n)
    probs = np.stack([_noisy(rng, labels, c, s) for s in strengths], axis=1)
    costs = np.ones(len(strengths)) if costs is None else np.asarray(costs, float)
    return Observations(probs, labels, tuple(f"b{i}" for i in range(len(strengths))), costs)


def test_expected_entropy_is_the_sum_over_classes_and_their_validation_vectors():
    rng = np.random.default_rng(0)
    posterior, vectors = _dirichlet(rng, 4, 3), _dirichlet(rng, 7, 3)
    vector_labels = np.array([0, 0, 1, 2, 2, 2, 1])
    expected = []
    for p in posterior:
        total = 0.0
        for y in range(3):
            mine = vectors[vector_labels == y]
            for v in mine:
                after = p * v / (p * v).sum()
                total += p[y] / len(mine) * float(-(after * np.log(after)).sum())
        expected.append(total)
    np.testing.assert_allclose(expected_entropy(posterior, vectors, vector_labels), expected, rtol=1e-12)


def test_the_confusion_channel_is_shrunk_counts_and_its_expected_entropy_a_sum_over_top_classes():
    rng = np.random.default_rng(5)
    model = _observations(rng, 30, 3, strengths=[2.0])
    channel = confusion_channel(model, prior=5.0)[0]
    np.testing.assert_allclose(channel.sum(axis=1), 1.0)
    top = model.probs[:, 0].argmax(axis=1)
    pooled = (top == model.labels).mean()
    for y in range(3):
        n_y = (model.labels == y).sum()
        right = ((top == y) & (model.labels == y)).sum()
        assert channel[y, y] == pytest.approx((right + 5.0 * pooled) / (n_y + 5.0))
    posterior = _dirichlet(rng, 4, 3)
    expected = []
    for p in posterior:
        total = 0.0
        for o in range(3):
            joint = p * channel[:, o]
            after = joint / joint.sum()
            total += joint.sum() * float(-(after * np.log(after)).sum())
        expected.append(total)
    np.testing.assert_allclose(expected_entropy_channel(posterior, channel), expected, rtol=1e-12)


@pytest.mark.parametrize("observation", ["vectors", "confusion"])
def test_a_behavior_that_is_always_right_is_chosen_first(observation):
    rng = np.random.default_rng(1)
    c = 5
    test = _observations(rng, 40, c, strengths=[0.0, 0.0])
    val = _observations(rng, 30, c, strengths=[0.0, 0.0])
    for obs in (test, val):  # behavior 1 is always right, behavior 0 says nothing
        obs.probs[:, 1] = np.eye(c)[obs.labels] * 0.96 + 0.01
        obs.probs[:, 0] = rng.dirichlet(np.full(c, 50.0), size=len(obs.labels))
    explored = greedy(test, val, observation=observation)
    assert (explored.orders[:, 0] == 1).all()
    assert explored.accuracy[0] == 1.0
    assert (fixed_order(test, [0, 1]).orders[:, 0] == 0).all()
    # per second, a right behavior 100 times dearer loses to a free uninformative one... only if the
    # uninformative one gains anything at all: give it a little
    test.probs[:, 0] = _noisy(rng, test.labels, c, 1.0)
    val.probs[:, 0] = _noisy(rng, val.labels, c, 1.0)
    dear = Observations(test.probs, test.labels, test.behaviors, np.array([0.1, 10.0]))
    assert (greedy(dear, val, per_second=True, observation=observation).orders[:, 0] == 0).all()
    assert (greedy(dear, val, observation=observation).orders[:, 0] == 1).all()


def test_the_stopping_rule_stops_at_the_first_behavior_that_reaches_the_threshold():
    rng = np.random.default_rng(2)
    test = _observations(rng, 60, 4, strengths=[0.5, 1.0, 1.5, 2.0])
    explored = greedy(test, _observations(rng, 40, 4, strengths=[0.5, 1.0, 1.5, 2.0]))
    for threshold in (0.5, 0.8, 0.95):
        stopped = stop_at(explored, threshold)
        for n, used in enumerate(stopped.used):
            tops = explored.top[n]
            assert (tops[: used - 1] < threshold).all()
            assert tops[used - 1] >= threshold or used == 4
        assert stopped.correct.mean() == pytest.approx(
            np.mean([explored.correct[n, u - 1] for n, u in enumerate(stopped.used)])
        )
    threshold = choose_threshold(explored, tolerance=0.01)
    best = max(stop_at(explored, t).correct.mean() for t in THRESHOLDS)
    assert stop_at(explored, threshold).correct.mean() >= best - 0.01
    assert all(stop_at(explored, t).correct.mean() < best - 0.01 for t in THRESHOLDS if t < threshold)


def test_the_oracle_bounds_every_fixed_order_and_the_whole_exploration_is_the_behavior_combination():
    rng = np.random.default_rng(3)
    obs = _observations(rng, 80, 6, strengths=[0.3, 0.8, 1.2, 0.1], costs=[1.0, 2.0, 0.5, 3.0])
    oracle, seconds, subsets = best_subsets(obs)
    for order in itertools.permutations(range(4)):
        assert (fixed_order(obs, order).accuracy <= oracle + 1e-12).all()
    assert seconds[-1] == pytest.approx(6.5) and subsets[-1] == (0, 1, 2, 3)
    orders = random_orders(obs, 20)
    assert all(np.array_equal(np.sort(e.orders, axis=1), np.tile(np.arange(4), (80, 1))) for e in orders)
    predictions = {
        b: {
            0: {
                "classes": list("abcdef"),
                "objects": [f"o{n}" for n in range(80)],
                "executions": [1] * 80,
                "labels": obs.labels,
                "probs": obs.probs[:, i],
            }
        }
        for i, b in enumerate(obs.behaviors)
    }
    assert fixed_order(obs, [2, 0, 3, 1]).accuracy[-1] == pytest.approx(combine_behaviors(predictions).mean)


def test_temperature_scaling_recovers_an_overconfident_models_temperature():
    rng = np.random.default_rng(4)
    logits = rng.normal(scale=2.0, size=(4000, 5))
    z = np.exp(logits - logits.max(axis=1, keepdims=True))
    calibrated = z / z.sum(axis=1, keepdims=True)
    labels = np.array([rng.choice(5, p=p) for p in calibrated])
    overconfident = calibrated**3 / (calibrated**3).sum(axis=1, keepdims=True)
    assert fit_temperature(overconfident, labels) == pytest.approx(3.0, rel=0.1)
    assert fit_temperature(calibrated, labels) == pytest.approx(1.0, rel=0.1)
    assert entropy(np.full(4, 0.25)) == pytest.approx(np.log(4))


def _gaussian_posteriors(rng, labels, c, behaviors):
    """Exact posteriors of independent observations ``x_b ~ N(1.5 e_y, I)`` (uniform prior): each behavior
    calibrated alone, and their product the exact posterior of all of them."""
    x = 1.5 * np.eye(c)[labels][:, None, :] + rng.normal(size=(len(labels), behaviors, c))
    return np.exp(1.5 * x) / np.exp(1.5 * x).sum(axis=-1, keepdims=True)


def test_temperatures_fitted_on_the_product_count_a_repeated_behavior_once():
    rng = np.random.default_rng(5)
    labels = rng.integers(0, 5, 4000)
    independent = _gaussian_posteriors(rng, labels, 5, 2)
    np.testing.assert_allclose(fit_pool_temperatures(independent, labels), [1.0, 1.0], rtol=0.1)
    repeated = np.repeat(independent[:, :1], 2, axis=1)  # the same evidence twice
    alone = np.array([fit_temperature(repeated[:, b], labels) for b in range(2)])
    pooled = fit_pool_temperatures(repeated, labels)
    np.testing.assert_allclose(alone, [1.0, 1.0], rtol=0.1)
    assert (1.0 / pooled).sum() == pytest.approx(1.0, rel=0.1)
    obs = Observations(repeated, labels, ("a", "b"), np.ones(2))
    assert product_nll(obs.tempered(pooled)) < product_nll(obs.tempered(alone)) - 0.05


def test_observations_refuse_mismatched_shapes():
    with pytest.raises(ValueError, match=r"probs \[N, B, C\]"):
        Observations(np.zeros((3, 2, 4)), np.zeros(2, int), ("a", "b"), np.ones(2))
    with pytest.raises(ValueError, match="order must be a permutation"):
        fixed_order(Observations(np.full((3, 2, 4), 0.25), np.zeros(3, int), ("a", "b"), np.ones(2)), [0, 0])


def test_a_sweep_with_validation_predictions_gets_the_active_selection_report(tmp_path):
    from omegaconf import OmegaConf

    from mmnet.evaluate import evaluate
    from tests.report.test_report import FOLDS, write_fake_run

    sweep = tmp_path / "sweep"
    for job, behavior in enumerate(("hold", "tap", "drop")):
        run = sweep / f"{job}_fusion_{behavior}"
        write_fake_run(run, behavior, "fusion", ["vision", "audio", "haptic"], seed=job, duration_s=1.0 + job)
        for k in range(FOLDS):  # validation objects of their own, explored as the test ones are
            val = torch.load(run / f"fold{k}" / "predictions.pt", weights_only=False)
            val["objects"] = [f"val_{o}" for o in val["objects"]]
            torch.save(val, run / f"fold{k}" / "val_predictions.pt")
    written = evaluate(OmegaConf.create({"run_dir": str(sweep), "ablation": False}))
    assert {"active_selection.md", "active_selection.csv", "active_selection.png"} <= set(written)
    text = (sweep / "report" / "active_selection.md").read_text()
    assert (
        "## fusion: 3 behaviors (hold, drop, tap)" in text and "oracle: best subset on the test fold" in text
    )
    rows = [
        line.split(",") for line in (sweep / "report" / "active_selection.csv").read_text().splitlines()[1:]
    ]
    accuracy = {(r[1], int(r[2])): float(r[3]) for r in rows}
    for k in (1, 2, 3):
        assert accuracy[("oracle", k)] >= max(accuracy[(s, k)] for s in ("fixed", "greedy", "cost")) - 1e-9
    assert len({accuracy[(s, 3)] for s in ("fixed", "random", "greedy", "cost", "oracle")}) == 1  # all three
