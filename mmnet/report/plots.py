"""Figures of paper 002: per-category F-score bars (Fig. 9), accuracy over time (Fig. 8), confusion matrices.

Figures are built with :class:`matplotlib.figure.Figure`, not pyplot: no global state and no GUI backend
(``savefig`` renders with Agg), so reports work on headless machines and inside notebooks alike.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from mmnet.report.over_time import Curve


def row_normalised(confusion: np.ndarray) -> np.ndarray:
    """Each row (true class) divided by its count; a class absent from the test set stays all zero."""
    confusion = np.asarray(confusion, dtype=np.float64)
    totals = confusion.sum(axis=1, keepdims=True)
    return np.divide(confusion, totals, out=np.zeros_like(confusion), where=totals > 0)


def confusion_figure(confusion: np.ndarray, classes: Sequence[str], title: str = "") -> Figure:
    """Row-normalised confusion matrix ``[C, C]`` (rows true class, columns predicted), as a heat map."""
    matrix = row_normalised(confusion)
    n = len(classes)
    size = max(4.0, 0.35 * n + 2.0)
    fig = Figure(figsize=(size + 1.0, size))
    ax = fig.add_subplot()
    image = ax.imshow(matrix, vmin=0.0, vmax=1.0, cmap="Blues")
    ax.set_xticks(range(n), classes, rotation=90)
    ax.set_yticks(range(n), classes)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    if n <= 12:
        for i in range(n):
            for j in range(n):
                color = "white" if matrix[i, j] > 0.5 else "black"
                ax.text(j, i, f"{matrix[i, j]:.2f}", ha="center", va="center", fontsize=7, color=color)
    ax.set_title(title)
    fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04, label="fraction of the true class")
    return fig


def fscore_figure(fscores: Mapping[str, Sequence[float]], classes: Sequence[str], title: str = "") -> Figure:
    """Grouped bars: one group per category, one bar per model (``fscores[label]`` = ``[C]`` F-scores)."""
    n, k = len(classes), max(1, len(fscores))
    width = 0.8 / k
    fig = Figure(figsize=(max(6.0, 0.45 * n * max(1, k / 2) + 2.0), 3.5))
    ax = fig.add_subplot()
    x = np.arange(n)
    for i, (label, values) in enumerate(fscores.items()):
        ax.bar(x + (i - (k - 1) / 2) * width, values, width, label=label)
    ax.set_xticks(x, classes, rotation=60, ha="right")
    ax.set_ylim(0.0, 1.15)  # headroom for the legend above bars of 1.0
    ax.set_yticks(np.linspace(0.0, 1.0, 6))
    ax.set_ylabel("F-score")
    ax.set_title(title)
    ax.legend(fontsize=8, ncols=min(k, 4), loc="upper right")
    return fig


def accuracy_over_time_figure(
    curves: Mapping[str, Mapping[str, Curve]], n_classes: int | None = None
) -> Figure:
    """One subplot per behavior (``curves[behavior][label]``), one line per model; chance level dashed."""
    behaviors = list(curves)
    cols = min(3, max(1, len(behaviors)))
    rows = math.ceil(len(behaviors) / cols) or 1
    fig = Figure(figsize=(4.0 * cols, 3.0 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax, behavior in zip(axes.flat, behaviors, strict=False):
        for label, curve in curves[behavior].items():
            ax.plot(curve.time_s, curve.accuracy, marker=".", label=label)
        if n_classes:
            ax.axhline(1.0 / n_classes, color="grey", linestyle="--", linewidth=0.8)
        ax.set_title(behavior)
        ax.set_ylim(0.0, 1.0)
        ax.set_xlabel("interaction time (s)")
        ax.set_ylabel("accuracy")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(behaviors) :]:
        ax.set_visible(False)
    return fig


def estimates_over_time_figure(
    time_s: Sequence[float],
    probs: np.ndarray,
    classes: Sequence[str],
    true_class: int,
    k: int = 5,
    title: str = "",
) -> Figure:
    """Paper 002's Fig. 7: the category probabilities of one example as the interaction goes on, for the
    ``k`` categories that reach the highest probability (the true one always among them, drawn bold).

    Args:
        time_s: ``[S]`` interaction times (s) of the estimates.
        probs: ``[S, C]`` the probabilities after each time.
        classes: the ``C`` category names.
        true_class: the example's category.
    """
    probs = np.asarray(probs)
    order = [int(c) for c in np.argsort(-probs.max(0))]
    shown = [true_class] + [c for c in order if c != true_class][: k - 1]
    fig = Figure(figsize=(5.5, 3.5), layout="constrained")
    ax = fig.subplots()
    for c in shown:
        width = 2.5 if c == true_class else 1.2
        ax.plot(
            time_s,
            probs[:, c],
            marker=".",
            linewidth=width,
            label=classes[c] + (" (true)" if c == true_class else ""),
        )
    ax.set_ylim(0.0, 1.0)
    ax.set_xlabel("interaction time (s)")
    ax.set_ylabel("probability")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    return fig


def timeline_figure(
    recordings: Sequence[tuple[str, np.ndarray, np.ndarray]],
    classes: Sequence[str],
    rate_hz: float,
    title: str = "",
) -> Figure:
    """True vs predicted segments per recording: ``(name, true [T], predicted [T])`` class indices at
    ``rate_hz``, one pair of colour bars per recording (top: true, bottom: predicted)."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    colours = [f"C{i}" for i in range(len(classes))]
    cmap = ListedColormap(colours)
    n = max(1, len(recordings))
    longest = max((len(t) for _, t, _ in recordings), default=1) / rate_hz
    fig = Figure(figsize=(min(16.0, 3.0 + 0.25 * longest), 0.9 * n + 1.2), layout="constrained")
    axes = fig.subplots(n, 1, squeeze=False)[:, 0]
    for ax, (name, true, pred) in zip(axes, recordings, strict=False):
        rows = np.stack([np.asarray(true), np.asarray(pred)])
        extent = (0.0, rows.shape[1] / rate_hz, 1.5, -0.5)
        ax.imshow(
            rows,
            aspect="auto",
            cmap=cmap,
            vmin=-0.5,
            vmax=len(classes) - 0.5,
            extent=extent,
            interpolation="nearest",
        )
        ax.set_yticks([0, 1], ["true", "predicted"], fontsize=7)
        ax.set_ylabel(name, rotation=0, ha="right", va="center", fontsize=8)
        ax.tick_params(axis="x", labelsize=7)
    axes[-1].set_xlabel("time (s)")
    handles = [Patch(color=c, label=name) for c, name in zip(colours, classes, strict=True)]
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(classes), 7), fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    return fig
