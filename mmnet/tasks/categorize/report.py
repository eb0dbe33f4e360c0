"""The categorization report: every table and figure of the categorization runs under a folder.

It reads only what training wrote (``results.json``, ``fold<k>/predictions.pt``), except for the
optional modality ablation, which loads each fold's ``best.ckpt`` and rebuilds the fold's test data from
the run's ``.hydra/config.yaml`` (:func:`load_test_batches`, also used by ``notebooks/analysis.ipynb``).
"""

from __future__ import annotations

import csv
import io
import json
import logging
import re
from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from omegaconf import DictConfig

from mmnet import files
from mmnet.errors import ConfigError
from mmnet.report.combine import Combined, combine_behaviors
from mmnet.report.over_time import Curve, accuracy_over_time, curves_csv
from mmnet.report.plots import (
    accuracy_over_time_figure,
    confusion_figure,
    estimates_over_time_figure,
    fscore_figure,
)
from mmnet.report.runs import Run, behavior_key, find_runs, labels_of, run_data_config
from mmnet.report.tables import metric_table
from mmnet.tasks.categorize.ablation import AblationRow, modality_ablation
from mmnet.tasks.categorize.active import active_report

if TYPE_CHECKING:
    from torch.utils.data import DataLoader

    from mmnet.data.cy101.prepare import PreparedData

log = logging.getLogger(__name__)

LoadTestBatches = Callable[[Path, int], Iterable[Mapping]]
"""``(run_dir, fold) -> that fold's test batches``."""


def test_batch_loader() -> LoadTestBatches:
    """A ``load_test_batches(run_dir, fold)`` that prepares each run's data once, however many folds."""
    # Imported here: the rest of the report reads files only, and should not pay for the data stack.
    from mmnet.data.cy101.datamodule import ExplorationDataModule
    from mmnet.data.cy101.prepare import prepare_data

    prepared: dict[Path, tuple[DictConfig, PreparedData]] = {}

    def load(run_dir: Path | str, fold: int) -> DataLoader:
        key = Path(run_dir).resolve()
        if key not in prepared:
            cfg = run_data_config(key)
            prepared[key] = (cfg, prepare_data(cfg))
            _warn_if_features_changed(key, prepared[key][1])
        cfg, data = prepared[key]
        match = [f for f in data.folds if f.index == fold]
        if not match:
            raise ValueError(f"fold {fold} is not among the folds {[f.index for f in data.folds]} of {key}")
        datamodule = ExplorationDataModule(
            data.features,
            match[0],
            batch_size=cfg.data.batch_size,
            num_workers=0,
            seed=cfg.seed + fold,
            modalities=list(cfg.model.modalities),
        )
        return datamodule.test_dataloader()

    return load


def _warn_if_features_changed(run_dir: Path, data: PreparedData) -> None:
    """Training recorded its feature cache entry, whose name hashes the feature settings and code version."""
    summary = run_dir / "data_summary.json"
    trained = json.loads(summary.read_text()).get("cache") if summary.is_file() else None
    rebuilt = data.features.meta.get("path")
    if trained and rebuilt and Path(trained).name != Path(rebuilt).name:
        log.warning(
            "%s: its features were rebuilt under other settings or feature code (%s, trained on %s): "
            "results on them may differ from the run's",
            run_dir,
            rebuilt,
            trained,
        )


def load_test_batches(run_dir: Path | str, fold: int) -> DataLoader:
    """Fold ``fold``'s test loader, rebuilt as training built it (same features, fold, normaliser, order).

    Raises:
        FileNotFoundError: when the run's config or data are missing.
        ValueError: for a fold the run did not have.
    """
    return test_batch_loader()(run_dir, fold)


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.-]+", "_", text).strip("_")


def _predictions(run: Run) -> dict[int, dict] | None:
    """Every fold's predictions, or ``None`` (logged) when a fold's file is missing."""
    missing = [str(run.predictions_path(k)) for k in run.folds if not run.predictions_path(k).is_file()]
    if missing:
        log.warning("%s: no %s; its time curve and combinations are left out", run.path, missing[0])
        return None
    return {k: run.predictions(k) for k in run.folds}


def _fscore_plots(runs: list[Run], out: Path) -> dict[str, Path]:
    written = {}
    by_behavior: dict[str, list[Run]] = defaultdict(list)
    for r in runs:
        by_behavior[r.behavior].append(r)
    for behavior, group in by_behavior.items():
        classes = group[0].classes
        fscores = {}
        for r in sorted(group, key=lambda r: labels_of(group).index(r.label)):
            if r.classes != classes:
                log.warning(
                    "%s: classes differ from %s; left out of the %s F-scores", r.path, classes, behavior
                )
                continue
            fscores[r.label] = np.mean([f["per_class_f1"] for f in r.results["folds"]], axis=0)
        name = f"fscore_{_slug(behavior)}.png"
        fig = fscore_figure(fscores, classes, title=f"{behavior}: F-score per category (mean over folds)")
        written[name] = files.save_figure(fig, out / name)
    return written


def _confusion_plots(runs: list[Run], out: Path) -> dict[str, Path]:
    written = {}
    for r in runs:
        confusion = np.sum([np.asarray(f["confusion"]) for f in r.results["folds"]], axis=0)
        name = f"confusion_{_slug(r.behavior)}_{_slug(r.label)}.png"
        title = f"{r.label} on {r.behavior} ({len(r.folds)} folds, row-normalised)"
        written[name] = files.save_figure(confusion_figure(confusion, r.classes, title), out / name)
    return written


def _time_curves(runs: list[Run], predictions: dict[Path, dict[int, dict] | None], out: Path) -> dict:
    curves: dict[str, dict[str, Curve]] = {}
    for r in runs:
        if predictions[r.path] is not None:
            curves.setdefault(r.behavior, {})[r.label] = accuracy_over_time(
                list(predictions[r.path].values())
            )
    if not curves:
        log.warning("no run has all its predictions: no accuracy-over-time curves")
        return {}
    n_classes = len(runs[0].classes) if len({len(r.classes) for r in runs}) == 1 else None
    return {
        "accuracy_over_time.png": files.save_figure(
            accuracy_over_time_figure(curves, n_classes), out / "accuracy_over_time.png"
        ),
        "accuracy_over_time.csv": files.write_text(out / "accuracy_over_time.csv", curves_csv(curves)),
    }


def example_of(predictions: dict[int, dict], example: str | None) -> tuple[int, int]:
    """The (fold, row) of the test example ``OBJECT/EXEC`` (``basket_cylinder/3``), or the first fold's first
    example when ``example`` is None.

    Raises:
        ValueError: naming the example and some that exist, when no fold tested it.
    """
    if example is None:
        return min(predictions), 0
    obj, _, execution = example.rpartition("/")
    for fold, p in sorted(predictions.items()):
        for row, (o, e) in enumerate(zip(p["objects"], p["executions"], strict=True)):
            if o == obj and str(e) == execution:
                return fold, row
    first = next(iter(predictions.values()))
    some = [f"{o}/{e}" for o, e in zip(first["objects"][:3], first["executions"][:3], strict=True)]
    raise ConfigError(f"eval.example={example!r}: no fold tested it; expected OBJECT/EXEC such as {some}")


def _estimates_plots(
    runs: list[Run], predictions: dict[Path, dict[int, dict] | None], out: Path, example: str | None
) -> dict[str, Path]:
    """Fig. 7 per run: one test example's category probabilities over the interaction."""
    written = {}
    for r in runs:
        fold_predictions = predictions[r.path]
        if fold_predictions is None or "probs_over_time" not in next(iter(fold_predictions.values())):
            continue
        fold, row = example_of(fold_predictions, example)
        p = fold_predictions[fold]
        name = f"estimates_{_slug(r.behavior)}_{_slug(r.label)}.png"
        title = (
            f"{r.label} on {r.behavior}: {p['objects'][row]}, execution {p['executions'][row]} (fold {fold})"
        )
        fig = estimates_over_time_figure(
            p["time_s"].numpy(),
            p["probs_over_time"][row].numpy(),
            p["classes"],
            int(p["labels"][row]),
            title=title,
        )
        written[name] = files.save_figure(fig, out / name)
    return written


def _combined(runs: list[Run], predictions: dict[Path, dict[int, dict] | None], out: Path) -> dict:
    rows: list[tuple[str, Combined, tuple[str, float]]] = []
    by_label: dict[str, list[Run]] = defaultdict(list)
    for r in runs:
        if predictions[r.path] is not None:
            by_label[r.label].append(r)
    for label in labels_of(runs):
        group = sorted(by_label.get(label, []), key=lambda r: behavior_key(r.behavior))
        if len(group) < 2:
            continue
        try:
            combined = combine_behaviors({r.behavior: predictions[r.path] for r in group})
        except ValueError as error:
            log.warning("%s: behaviors not combined: %s", label, error)
            continue
        best = max(group, key=lambda r: r.results["accuracy"]["mean"])
        rows.append((label, combined, (best.behavior, 100 * best.results["accuracy"]["mean"])))
    if not rows:
        log.info("no model was run on two or more behaviors: nothing to combine")
        return {}
    lines = [
        "Behaviors combined per model: the class probabilities of the same object and execution, in the same",
        "fold, multiplied across behaviors (summed log probabilities); accuracy (%) mean ± std over folds.",
        "",
        "| model | behaviors combined | examples | accuracy (%) | best single behavior (%) |",
        "|---|---|---:|:---:|:---:|",
    ]
    table = io.StringIO()
    writer = csv.writer(table, lineterminator="\n")
    writer.writerow(
        ["model", "behaviors", "examples", "accuracy_mean", "accuracy_std", "best_single", "best_acc"]
    )
    for label, c, (best, best_acc) in rows:
        names = ", ".join(c.behaviors)
        cell = f"{100 * c.mean:.1f} ± {100 * c.std:.1f}"
        lines.append(f"| {label} | {names} | {int(c.examples.sum())} | {cell} | {best_acc:.1f} ({best}) |")
        writer.writerow(
            [label, " ".join(c.behaviors), int(c.examples.sum()), f"{100 * c.mean:.3f}", f"{100 * c.std:.3f}"]
            + [best, f"{best_acc:.3f}"]
        )
    return {
        "combined_behaviors.md": files.write_text(out / "combined_behaviors.md", "\n".join(lines) + "\n"),
        "combined_behaviors.csv": files.write_text(out / "combined_behaviors.csv", table.getvalue()),
    }


def _ablations(runs: list[Run], out: Path, load_batches: LoadTestBatches) -> dict:
    results: list[tuple[Run, list[AblationRow]]] = []
    for r in runs:
        if not r.is_multimodal:
            continue
        missing = [str(r.checkpoint_path(k)) for k in r.folds if not r.checkpoint_path(k).is_file()]
        if missing:
            log.info("%s: no %s; modality ablation skipped", r.path, missing[0])
            continue
        try:
            batches = {k: load_batches(r.path, k) for k in r.folds}
            results.append((r, modality_ablation(r.path, batches, r.modalities)))
        except (FileNotFoundError, ValueError) as error:
            log.warning("%s: modality ablation skipped: %s", r.path, error)
    if not results:
        return {}
    lines = [
        "Test accuracy (%) of each multimodal model with all its modalities and with each one removed",
        "(`modalities=` of the model's forward), mean ± std over folds.",
        "",
        "| behavior | model | setting | modalities | accuracy (%) |",
        "|---|---|---|---|:---:|",
    ]
    table = io.StringIO()
    writer = csv.writer(table, lineterminator="\n")
    writer.writerow(["behavior", "model", "setting", "modalities", "accuracy_mean", "accuracy_std"])
    for r, rows in results:
        for row in rows:
            used = " ".join(row.modalities)
            cell = f"{100 * row.mean:.1f} ± {100 * row.std:.1f}"
            lines.append(f"| {r.behavior} | {r.label} | {row.name} | {used} | {cell} |")
            writer.writerow(
                [r.behavior, r.label, row.name, used, f"{100 * row.mean:.3f}", f"{100 * row.std:.3f}"]
            )
    return {
        "modality_ablation.md": files.write_text(out / "modality_ablation.md", "\n".join(lines) + "\n"),
        "modality_ablation.csv": files.write_text(out / "modality_ablation.csv", table.getvalue()),
    }


def categorize_report(
    root: Path,
    out: Path,
    ablation: bool = True,
    load_batches: LoadTestBatches | None = None,
    example: str | None = None,
):
    """Write the categorization files of the runs at or under ``root`` into ``out``.

    Args:
        root: a run folder or a sweep of them.
        out: the report folder.
        ablation: run the modality ablation of multimodal runs whose checkpoints exist.
        load_batches: ``(run_dir, fold) -> test batches`` for the ablation; default
            :func:`test_batch_loader`, which rebuilds them from each run's config and data.
        example: the test example of the Fig. 7 plots, ``OBJECT/EXEC``; None: each run's first.

    Returns:
        ``(written, table)``: file name -> path of every file written (``accuracy_table.{md,csv}``,
        ``macro_f1_table.{md,csv}``, ``fscore_<behavior>.png``, ``confusion_<behavior>_<model>.png``,
        ``accuracy_over_time.{png,csv}``, ``estimates_<behavior>_<model>.png`` (Fig. 7), and where they
        apply ``combined_behaviors.{md,csv}``, ``active_selection.{md,csv,png}`` (which behavior next,
        `mmnet.tasks.categorize.active`) and ``modality_ablation.{md,csv}``), and the accuracy table in
        Markdown.
    """
    runs = find_runs(root)
    tables = {metric: metric_table(runs, metric) for metric in ("accuracy", "macro_f1")}
    written: dict[str, Path] = {}
    for metric, table in tables.items():
        written[f"{metric}_table.md"] = files.write_text(out / f"{metric}_table.md", table.to_markdown())
        written[f"{metric}_table.csv"] = files.write_text(out / f"{metric}_table.csv", table.to_csv())
    written |= _fscore_plots(runs, out)
    written |= _confusion_plots(runs, out)
    predictions = {r.path: _predictions(r) for r in runs}
    written |= _time_curves(runs, predictions, out)
    written |= _estimates_plots(runs, predictions, out, example)
    written |= _combined(runs, predictions, out)
    written |= active_report(runs, out)
    if ablation:
        written |= _ablations(runs, out, load_batches or test_batch_loader())
    return written, f"{len(runs)} run(s)\n\n{tables['accuracy'].to_markdown()}"
