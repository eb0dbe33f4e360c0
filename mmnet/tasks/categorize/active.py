"""Active behavior selection over a sweep of behaviors (`mmnet.report.active` on the runs' predictions).

For each model run on two or more behaviors, and each fold all of them ran: the test objects'
executions are explored behavior by behavior with every strategy of `mmnet.report.active`, and the
validation objects' executions (``val_predictions.pt``) give everything a strategy may learn: how the
behaviors' probabilities are calibrated before they are multiplied (`mmnet.report.active.CALIBRATIONS`,
by the validation log-loss of the product of all behaviors, each half of the executions scored with
temperatures fitted on the other), the observation models of the information gain, and the stopping
threshold. Writes ``active_selection.{md,csv,png}``.
"""

from __future__ import annotations

import csv
import io
import logging
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from mmnet import files
from mmnet.report.active import (
    CALIBRATIONS,
    OBSERVATION_MODELS,
    Exploration,
    Observations,
    best_subsets,
    calibration_temperatures,
    choose_threshold,
    fixed_order,
    greedy,
    product_nll,
    random_orders,
    stop_at,
)
from mmnet.report.combine import align
from mmnet.report.runs import Run, behavior_key, labels_of, load_predictions

log = logging.getLogger(__name__)

RANDOM_ORDERS = 100
STRATEGIES = ("fixed", "random", "greedy", "cost", "oracle")
LABELS = {
    "fixed": "paper's order",
    "random": f"random order (mean of {RANDOM_ORDERS})",
    "greedy": "greedy information gain",
    "cost": "information gain per second",
    "oracle": "oracle: best subset on the test fold",
}


def observations(runs: list[Run], fold: int, split: str) -> tuple[Observations, np.ndarray]:
    """The fold's examples (object executions) that every run has, in ``split`` (``test``: the runs'
    ``predictions.pt``, ``val``: ``val_predictions.pt``), behaviors in the paper's order, and each
    example's execution number.

    Raises:
        FileNotFoundError: for a run without the fold's file; ValueError: for runs that disagree on the
            classes or an example's label, or share no example (`mmnet.report.combine.align`).
    """
    runs = sorted(runs, key=lambda r: behavior_key(r.behavior))
    name = "predictions.pt" if split == "test" else "val_predictions.pt"
    parts = {r.behavior: load_predictions(r.path / f"fold{fold}" / name) for r in runs}
    common, probs, labels = align(parts, f"fold {fold}")
    if not common:
        raise ValueError(f"fold {fold}: the behaviors share no {split} example")
    costs = np.array([float(np.asarray(p["time_s"])[-1]) for p in parts.values()])
    executions = np.array([e for _, e in common])
    return Observations(probs, labels, tuple(parts), costs), executions


def _rows(obs: Observations, rows: np.ndarray) -> Observations:
    return Observations(obs.probs[rows], obs.labels[rows], obs.behaviors, obs.costs_s)


def _halves(executions: np.ndarray) -> list[np.ndarray] | None:
    """The validation examples split by the parity of their execution; None with one execution per
    object (nothing to hold out)."""
    halves = [np.flatnonzero(executions % 2 == 1), np.flatnonzero(executions % 2 == 0)]
    return halves if all(len(h) for h in halves) else None


def cross_fitted_nll(val: Observations, executions: np.ndarray, calibration: str) -> float:
    """The validation log-loss of the product of all behaviors under ``calibration``, each half of the
    executions tempered with temperatures fitted on the other half (in-sample without halves)."""
    halves = _halves(executions)
    if halves is None:
        return product_nll(val.tempered(calibration_temperatures(calibration, val)))
    losses = [
        product_nll(
            _rows(val, halves[k]).tempered(calibration_temperatures(calibration, _rows(val, halves[1 - k])))
        )
        * len(halves[k])
        for k in (0, 1)
    ]
    return sum(losses) / len(executions)


def cross_fitted(
    val: Observations, executions: np.ndarray, observation: str, per_second: bool
) -> Exploration:
    """The validation examples explored by greedy information gain with observation models they did not
    build: the executions split by parity, each half explored with the other half's model (with a single
    execution per object, in-sample)."""
    halves = _halves(executions)
    if halves is None:
        return greedy(val, val, per_second, observation)
    parts = [
        greedy(_rows(val, halves[1 - k]), _rows(val, halves[k]), per_second, observation) for k in (0, 1)
    ]
    return Exploration(
        *(np.concatenate([getattr(e, f) for e in parts]) for f in ("orders", "correct", "seconds", "top"))
    )


@dataclass(frozen=True)
class FoldResult:
    """One fold's explorations of its test examples (see `mmnet.report.active`)."""

    fold: int
    behaviors: tuple[str, ...]
    calibration: str
    observation: str
    explorations: dict[str, Exploration]
    random: list[Exploration]
    oracle: tuple[np.ndarray, np.ndarray, list[tuple[int, ...]]]
    stopping: dict[str, tuple[float, dict]]


def explore_fold(runs: list[Run], fold: int, seed: int = 0) -> FoldResult:
    """Every strategy on one fold; the calibration, observation models and stopping thresholds from its
    validation examples only."""
    (test, _), (val, executions) = observations(runs, fold, "test"), observations(runs, fold, "val")
    if test.behaviors != val.behaviors:
        raise ValueError(f"fold {fold}: test and validation examples cover different behaviors")
    losses = {c: cross_fitted_nll(val, executions, c) for c in CALIBRATIONS}
    calibration = min(CALIBRATIONS, key=losses.get)  # ties: the first
    temperatures = calibration_temperatures(calibration, val)
    test, val = test.tempered(temperatures), val.tempered(temperatures)
    scores = {
        kind: float(cross_fitted(val, executions, kind, per_second=False).accuracy.mean())
        for kind in OBSERVATION_MODELS
    }
    observation = max(OBSERVATION_MODELS, key=scores.get)  # ties: the first
    order = list(range(len(test.behaviors)))  # the paper's order (observations sorts the runs so)
    explorations = {
        "fixed": fixed_order(test, order),
        "greedy": greedy(test, val, observation=observation),
        "cost": greedy(test, val, per_second=True, observation=observation),
    }
    stopping = {}
    for name, per_second in (("greedy", False), ("cost", True)):
        threshold = choose_threshold(cross_fitted(val, executions, observation, per_second))
        stopped = stop_at(explorations[name], threshold)
        stopping[name] = (
            threshold,
            {
                "accuracy": float(stopped.correct.mean()),
                "behaviors": float(stopped.used.mean()),
                "seconds": float(stopped.seconds.mean()),
            },
        )
    return FoldResult(
        fold,
        test.behaviors,
        calibration,
        observation,
        explorations,
        random_orders(test, RANDOM_ORDERS, seed),
        best_subsets(test),
        stopping,
    )


@dataclass(frozen=True)
class Curves:
    """Accuracy (%) and mean seconds after 1..B behaviors, per strategy, mean over folds; the random
    orders' spread (std over orders of the fold-mean accuracy)."""

    accuracy: dict[str, np.ndarray]
    seconds: dict[str, np.ndarray]
    random_std: np.ndarray


def curves(results: list[FoldResult]) -> Curves:
    accuracy: dict[str, np.ndarray] = {}
    seconds: dict[str, np.ndarray] = {}
    for name in ("fixed", "greedy", "cost"):
        accuracy[name] = 100 * np.mean([r.explorations[name].accuracy for r in results], axis=0)
        seconds[name] = np.mean([r.explorations[name].mean_seconds for r in results], axis=0)
    per_order = 100 * np.mean([[e.accuracy for e in r.random] for r in results], axis=0)  # [orders, B]
    accuracy["random"] = per_order.mean(axis=0)
    seconds["random"] = np.mean([[e.mean_seconds for e in r.random] for r in results], axis=(0, 1))
    accuracy["oracle"] = 100 * np.mean([r.oracle[0] for r in results], axis=0)
    seconds["oracle"] = np.mean([r.oracle[1] for r in results], axis=0)
    return Curves(accuracy, seconds, per_order.std(axis=0))


def _figure(label: str, c: Curves) -> Figure:
    fig = Figure(figsize=(11, 4.2))
    by_count, by_time = fig.subplots(1, 2)
    k = np.arange(1, len(c.accuracy["fixed"]) + 1)
    for name in STRATEGIES:
        style = {"linestyle": "--", "color": "grey"} if name == "oracle" else {"marker": "o", "markersize": 3}
        by_count.plot(k, c.accuracy[name], label=LABELS[name], **style)
        by_time.plot(c.seconds[name], c.accuracy[name], label=LABELS[name], **style)
    band = (c.accuracy["random"] - c.random_std, c.accuracy["random"] + c.random_std)
    by_count.fill_between(k, *band, alpha=0.2, color="C1")
    by_count.set(
        xlabel="behaviors performed", ylabel="accuracy (%)", xticks=k, title=f"{label}: by behaviors"
    )
    by_time.set(xlabel="interaction time (s)", ylabel="accuracy (%)", title=f"{label}: by seconds")
    by_count.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return fig


def _markdown(label: str, results: list[FoldResult], c: Curves) -> list[str]:
    b = len(results[0].behaviors)
    full_acc, full_s = c.accuracy["fixed"][-1], c.seconds["fixed"][-1]
    lines = [
        f"## {label}: {b} behaviors ({', '.join(results[0].behaviors)}), folds "
        f"{', '.join(str(r.fold) for r in results)}",
        "",
        "Test accuracy (%) after k behaviors, mean over folds; in brackets the mean interaction time (s).",
        f"Random: the mean of {RANDOM_ORDERS} orders ± their spread. The oracle picks the best subset of",
        "each size on the test examples themselves: an upper bound, not a strategy.",
        "",
        "| k | " + " | ".join(LABELS[s] for s in STRATEGIES) + " | greedy > random |",
        "|---:|" + "---:|" * len(STRATEGIES) + ":---:|",
    ]
    for i in range(b):
        cells = []
        for s in STRATEGIES:
            spread = f" ± {c.random_std[i]:.1f}" if s == "random" else ""
            cells.append(f"{c.accuracy[s][i]:.1f}{spread} ({c.seconds[s][i]:.1f})")
        above = "yes" if c.accuracy["greedy"][i] > c.accuracy["random"][i] else "no"
        lines.append(f"| {i + 1} | " + " | ".join(cells) + f" | {above if i < b - 1 else '(all)'} |")
    lines += [
        "",
        f"Calibration per fold: {', '.join(r.calibration for r in results)} (of none, a temperature per",
        "behavior fitted alone, and temperatures fitted on the product; chosen by the validation log-loss",
        "of the product of all behaviors, each half of the executions tempered as fitted on the other).",
        f"Observation model of the information gain, per fold: {', '.join(r.observation for r in results)}",
        "(chosen by greedy accuracy on validation executions explored with the other executions' model).",
        "",
        "Stopping rule: stop once the top posterior reaches the threshold chosen on the validation objects",
        "(the lowest within 1 point of the best threshold there, cross-fitted as above).",
        "",
        "| strategy | thresholds | accuracy (%) | behaviors | seconds | all behaviors: accuracy, seconds |",
        "|---|---|---:|---:|---:|---|",
    ]
    for name in ("greedy", "cost"):
        thresholds = ", ".join(f"{r.stopping[name][0]:g}" for r in results)
        acc = 100 * np.mean([r.stopping[name][1]["accuracy"] for r in results])
        used = np.mean([r.stopping[name][1]["behaviors"] for r in results])
        secs = np.mean([r.stopping[name][1]["seconds"] for r in results])
        lines.append(
            f"| {LABELS[name]} | {thresholds} | {acc:.1f} | {used:.2f} | {secs:.1f} | "
            f"{full_acc:.1f}, {full_s:.1f} |"
        )
    return lines


def active_report(runs: list[Run], out: Path) -> dict[str, Path]:
    """``active_selection.{md,csv,png}`` for each model run on two or more behaviors whose folds kept
    their validation predictions; nothing when none was."""
    by_label: dict[str, list[Run]] = defaultdict(list)
    for r in runs:
        by_label[r.label].append(r)
    sections, rows, figures = [], [], {}
    for label in labels_of(runs):
        group = by_label.get(label, [])
        if len({r.behavior for r in group}) < 2 or len({r.behavior for r in group}) != len(group):
            continue
        folds = sorted(set.intersection(*(set(r.folds) for r in group)))
        folds = [
            f for f in folds if all((r.path / f"fold{f}" / "val_predictions.pt").is_file() for r in group)
        ]
        if not folds:
            log.info("%s: no fold with validation predictions for every behavior: no active selection", label)
            continue
        results = [explore_fold(group, f) for f in folds]
        c = curves(results)
        sections += [*_markdown(label, results, c), ""]
        for s in STRATEGIES:
            for i, (a, t) in enumerate(zip(c.accuracy[s], c.seconds[s], strict=True)):
                rows.append([label, s, i + 1, f"{a:.3f}", f"{t:.3f}"])
        figures[f"active_selection_{label}.png" if len(by_label) > 1 else "active_selection.png"] = _figure(
            label, c
        )
    if not sections:
        return {}
    table = io.StringIO()
    writer = csv.writer(table, lineterminator="\n")
    writer.writerow(["model", "strategy", "behaviors", "accuracy", "seconds"])
    writer.writerows(rows)
    written = {
        "active_selection.md": files.write_text(out / "active_selection.md", "\n".join(sections)),
        "active_selection.csv": files.write_text(out / "active_selection.csv", table.getvalue()),
    }
    for name, fig in figures.items():
        written[name] = files.save_figure(fig, out / name)
    return written
