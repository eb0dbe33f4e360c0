"""Per-behavior x per-model tables of a fold-aggregated metric (paper 002's Table I), as Markdown and CSV."""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass

from mmnet.report.runs import Run, behaviors_of, labels_of

METRICS = {"accuracy": ("accuracy (%)", 100.0, 1), "macro_f1": ("macro F1", 1.0, 3)}
"""results.json key -> (title, scale, decimals)."""


@dataclass(frozen=True)
class MetricTable:
    """``cells[(behavior, label)] = (mean, std)`` over folds, scaled (accuracy in %).

    Attributes:
        metric: the ``results.json`` key (``accuracy`` or ``macro_f1``).
        rows: behaviors in the paper's order.
        columns: run labels (vision, audio, haptic, fusion, then others).
        cells: the mean and standard deviation (``ddof=0``, as in ``results.json``) over folds.
        folds: ``folds[(behavior, label)]`` = the number of folds behind the cell.
    """

    metric: str
    rows: list[str]
    columns: list[str]
    cells: dict[tuple[str, str], tuple[float, float]]
    folds: dict[tuple[str, str], int]

    @property
    def title(self) -> str:
        return METRICS[self.metric][0]

    def cell_text(self, behavior: str, label: str) -> str:
        """``"mean ± std"``, or an en dash where no run exists."""
        if (behavior, label) not in self.cells:
            return "–"
        mean, std = self.cells[(behavior, label)]
        decimals = METRICS[self.metric][2]
        return f"{mean:.{decimals}f} ± {std:.{decimals}f}"

    def to_markdown(self) -> str:
        header = ["behavior", *self.columns]
        lines = [
            "| " + " | ".join(header) + " |",
            "|" + "|".join(["---"] + [":---:"] * len(self.columns)) + "|",
        ]
        for b in self.rows:
            lines.append("| " + " | ".join([b, *(self.cell_text(b, c) for c in self.columns)]) + " |")
        folds = sorted(set(self.folds.values()))
        note = f"{self.title}, mean ± std over {'/'.join(map(str, folds))} folds (object-based)."
        return note + "\n\n" + "\n".join(lines) + "\n"

    def to_csv(self) -> str:
        """One row per behavior; ``<label>_mean`` and ``<label>_std`` columns, empty where no run exists."""
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(["behavior", *(f"{c}_{s}" for c in self.columns for s in ("mean", "std"))])
        decimals = METRICS[self.metric][2] + 2
        for b in self.rows:
            row = [b]
            for c in self.columns:
                cell = self.cells.get((b, c))
                row += ["", ""] if cell is None else [f"{v:.{decimals}f}" for v in cell]
            writer.writerow(row)
        return out.getvalue()


def metric_table(runs: list[Run], metric: str = "accuracy") -> MetricTable:
    """The table of ``metric`` over ``runs`` (each run's ``results.json`` mean and std over folds).

    Raises:
        ValueError: for an unknown metric, or two runs with the same behavior and label.
    """
    if metric not in METRICS:
        raise ValueError(f"metric {metric!r}: expected one of {list(METRICS)}")
    scale = METRICS[metric][1]
    cells, folds = {}, {}
    for r in runs:
        key = (r.behavior, r.label)
        if key in cells:
            raise ValueError(f"two runs of {r.label} on {r.behavior}; the second is {r.path}")
        summary = r.results[metric]
        cells[key] = (scale * float(summary["mean"]), scale * float(summary["std"]))
        folds[key] = len(summary.get("per_fold", r.results["folds"]))
    return MetricTable(metric, behaviors_of(runs), labels_of(runs), cells, folds)
