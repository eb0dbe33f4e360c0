"""Tables and figures of segmentation runs (``task=segment``, paper 000), written into ``<dir>/report/``.

- ``segmentation_table.{md,csv}``: per run, isolated accuracy (classical HMMs), frame accuracy, edit and
  F1@{10,25,50}, mean +- std over folds;
- ``isolated_per_class.{md,csv}`` and ``frame_per_class.{md,csv}``: per run, the diagonal of the
  row-normalised confusion (the paper's Tables II and III layout: rows settings, columns classes);
- ``confusion_isolated_<run>.{md,png}`` (Table I) and ``confusion_frames_<run>.{md,png}`` (Table IV);
- ``audio_coefficients.{md,csv,png}`` (Fig. 6): isolated accuracy against n of a[1..n], for runs that
  differ only in ``data.features.audio_coefficients``;
- ``timeline_<run>_fold<k>.png``: true and predicted segments of every test recording.

It reads only what training wrote: ``results.json`` and ``fold<k>/predictions.pt``.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure
from omegaconf import OmegaConf

from mmnet import files
from mmnet.report.plots import confusion_figure, row_normalised, timeline_figure
from mmnet.report.runs import task_of
from mmnet.tasks.segment.task import resolved

log = logging.getLogger(__name__)

SHORT = {
    "open milk box": "OM",
    "pour milk": "PM",
    "close milk box": "CM",
    "open cereal box": "OB",
    "pour cereals": "PC",
    "close cereal box": "CB",
    "garbage": "N",
}
"""The paper's column abbreviations (N: the null/garbage class)."""
SCORES = (
    ("isolated_accuracy", "isolated acc. (%)", 100.0),
    ("isolated_average_accuracy", "isolated avg. acc. (%)", 100.0),
    ("frame_accuracy", "frame acc. (%)", 100.0),
    ("edit", "edit", 1.0),
    ("f1@10", "F1@10", 1.0),
    ("f1@25", "F1@25", 1.0),
    ("f1@50", "F1@50", 1.0),
)
FEATURE_RATE_HZ = 120.0


@dataclass(frozen=True)
class SegmentRun:
    """One finished segmentation run: its folder, a label for tables, and its ``results.json``."""

    path: Path
    label: str
    results: dict = field(repr=False)

    @property
    def classes(self) -> list[str]:
        return list(self.results["classes"])

    @property
    def folds(self) -> list[int]:
        return [int(f["fold"]) for f in self.results["folds"]]


def _label(path: Path, results: dict) -> str:
    """``hmm audio a5``, ``hmm audio+pose d early a5``, ``ctc audio+pose d early a5 grammar transcript
    viterbi 2 restarts``: grammar where decoding goes through the task grammar, the transcript loss of
    transcript-supervised runs (``forward`` for runs older than the option, which trained that way), and
    the trainings per fold where there were several."""
    cfg_path = path / ".hydra" / "config.yaml"
    cfg = OmegaConf.load(cfg_path) if cfg_path.is_file() else None
    modalities = results.get("modalities", [])
    features = results.get("features", {})
    parts = [results.get("model", "?"), "+".join(modalities)]
    if "pose" in modalities:
        parts.append(str(features.get("pose", "")))
    if len(modalities) > 1 and cfg is not None:
        parts.append(str(OmegaConf.select(cfg, "model.fusion", default="")))
    if "audio" in modalities:
        parts.append(f"a{features.get('audio_coefficients', '?')}")
    model = resolved(OmegaConf.to_container(cfg.model, resolve=True)) if cfg is not None else {}
    if model.get("grammar"):
        parts.append("grammar")
    if model.get("supervision") == "transcript":
        parts.append(f"transcript {model.get('transcript_loss') or 'forward'}")
    if int(model.get("restarts") or 1) > 1:
        parts.append(f"{model['restarts']} restarts")
    if len(results.get("classes", [])) == 3:
        parts.append("3 classes")
    if results.get("cv") == "random":
        parts.append("random splits")
    return " ".join(p for p in parts if p)


def find_segment_runs(root: Path) -> list[SegmentRun]:
    """Every segmentation run at or under ``root``; labels made unique by the folder name."""
    paths = sorted(p.parent for p in Path(root).rglob("results.json") if task_of(p) == "segment")
    runs = [SegmentRun(p, _label(p, r := json.loads((p / "results.json").read_text())), r) for p in paths]
    counts: dict[str, int] = {}
    for r in runs:
        counts[r.label] = counts.get(r.label, 0) + 1
    return [
        SegmentRun(r.path, f"{r.label} ({r.path.name})", r.results) if counts[r.label] > 1 else r
        for r in runs
    ]


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", text).strip("_")


def _cell(stats: dict | None, scale: float) -> str:
    if not stats:
        return "-"
    return f"{scale * stats['mean']:.1f} ± {scale * stats['std']:.1f}"


def _summary(runs: list[SegmentRun]) -> tuple[str, str]:
    header = ["run", *(title for _, title, _ in SCORES)]
    lines = [
        "Segmentation runs, mean ± std over folds. Isolated: pre-segmented labelled segments classified by",
        "the maximum forward likelihood (classical HMMs); the average accuracy is the paper's, the mean of",
        "the row-normalised confusion's diagonal. Frames: 120 Hz frame labels of the continuous decoding;",
        "edit and F1@k as the MS-TCN evaluation computes them, garbage as background.",
        "",
        "| " + " | ".join(header) + " |",
        "|---|" + "---:|" * len(SCORES),
    ]
    table = io.StringIO()
    writer = csv.writer(table, lineterminator="\n")
    writer.writerow(["run", *(f"{k}_{s}" for k, _, _ in SCORES for s in ("mean", "std")), "folds", "path"])
    for r in runs:
        res = r.results
        lines.append("| " + " | ".join([r.label, *(_cell(res.get(k), s) for k, _, s in SCORES)]) + " |")
        values = []
        for key, _, scale in SCORES:
            stats = res.get(key)
            values += [f"{scale * stats['mean']:.3f}", f"{scale * stats['std']:.3f}"] if stats else ["", ""]
        writer.writerow([r.label, *values, len(r.folds), str(r.path)])
    return "\n".join(lines) + "\n", table.getvalue()


FOLD_SCORES = tuple(score for score in SCORES if not score[0].startswith("isolated"))
"""The continuous-segmentation scores, reported per fold (isolated ones are in the summary)."""


def _per_fold(runs: list[SegmentRun]) -> tuple[str, str]:
    """Each run's continuous-segmentation scores on each of its folds (``segmentation_folds.md/csv``):
    what a comparison fold by fold, on the same test subjects, reads."""
    header = ["run", "fold", *(title for _, title, _ in FOLD_SCORES)]
    lines = [
        "Continuous segmentation per fold (each fold tests the same subjects in every run of a sweep).",
        "",
        "| " + " | ".join(header) + " |",
        "|---|---:|" + "---:|" * len(FOLD_SCORES),
    ]
    table = io.StringIO()
    writer = csv.writer(table, lineterminator="\n")
    writer.writerow(["run", "fold", *(key for key, _, _ in FOLD_SCORES), "path"])
    for r in runs:
        for fold in r.results["folds"]:
            values = [fold.get(key) for key, _, _ in FOLD_SCORES]
            cells = [
                "-" if v is None else f"{scale * v:.1f}"
                for v, (_, _, scale) in zip(values, FOLD_SCORES, strict=True)
            ]
            lines.append("| " + " | ".join([r.label, str(fold["fold"]), *cells]) + " |")
            writer.writerow(
                [r.label, fold["fold"], *("" if v is None else f"{v:.4f}" for v in values), str(r.path)]
            )
    return "\n".join(lines) + "\n", table.getvalue()


def _per_class(runs: list[SegmentRun], key: str, what: str) -> tuple[str, str] | None:
    rows = [(r, np.asarray(r.results[key])) for r in runs if key in r.results]
    if not rows:
        return None
    classes = rows[0][0].classes
    short = [SHORT.get(c, c) for c in classes]
    lines = [
        f"{what}: fraction of each class's {'segments' if 'isolated' in key else 'frames'} recognised "
        "(diagonal of the row-normalised confusion, mean over folds).",
        "",
        "| run | " + " | ".join(short) + " | mean |",
        "|---|" + "---:|" * (len(short) + 1),
    ]
    table = io.StringIO()
    writer = csv.writer(table, lineterminator="\n")
    writer.writerow(["run", *classes, "mean"])
    for r, matrix in rows:
        diagonal = np.diag(row_normalised(matrix))
        lines.append(
            f"| {r.label} | " + " | ".join(f"{v:.2f}" for v in diagonal) + f" | {diagonal.mean():.2f} |"
        )
        writer.writerow([r.label, *(f"{v:.4f}" for v in diagonal), f"{diagonal.mean():.4f}"])
    return "\n".join(lines) + "\n", table.getvalue()


def _confusion_markdown(matrix: np.ndarray, classes: list[str], title: str) -> str:
    short = [SHORT.get(c, c) for c in classes]
    norm = row_normalised(matrix)
    lines = [title, "", "| true \\ predicted | " + " | ".join(short) + " |", "|---|" + "---:|" * len(short)]
    for name, row in zip(classes, norm, strict=True):
        lines.append(f"| {name} | " + " | ".join(f"{v:.2f}" for v in row) + " |")
    return "\n".join(lines) + "\n"


def _coefficients(runs: list[SegmentRun], out: Path) -> dict[str, Path]:
    """The paper's Fig. 6: isolated accuracy against the number n of audio coefficients a[1..n], for
    every group of runs that differ only in n (``audio_coefficients.{md,csv,png}``)."""
    groups: dict[str, list[tuple[int, SegmentRun]]] = {}
    for r in runs:
        n = r.results.get("features", {}).get("audio_coefficients")
        if "audio" in r.results.get("modalities", []) and n is not None and "isolated_accuracy" in r.results:
            groups.setdefault(re.sub(r"\ba\d+\b ?", "", r.label).strip(), []).append((int(n), r))
    groups = {k: sorted(v, key=lambda item: item[0]) for k, v in groups.items() if len({n for n, _ in v}) > 1}
    if not groups:
        return {}
    lines = [
        "Isolated accuracy (%) against the number n of audio coefficients a[1..n] (Fig. 6), mean ± std.",
        "",
    ]
    table = io.StringIO()
    writer = csv.writer(table, lineterminator="\n")
    writer.writerow(["runs", "n", "isolated_accuracy_mean", "isolated_accuracy_std", "average_accuracy_mean"])
    fig = Figure(figsize=(5.5, 3.5), layout="constrained")
    ax = fig.subplots()
    for name, members in groups.items():
        lines += [f"{name}:", "", "| n | isolated acc. (%) | isolated avg. acc. (%) |", "|---:|---:|---:|"]
        for n, r in members:
            accuracy, average = r.results["isolated_accuracy"], r.results.get("isolated_average_accuracy")
            lines.append(f"| {n} | {_cell(accuracy, 100.0)} | {_cell(average, 100.0)} |")
            writer.writerow([name, n, accuracy["mean"], accuracy["std"], average["mean"] if average else ""])
        lines.append("")
        ns = [n for n, _ in members]
        means = np.array([100 * r.results["isolated_accuracy"]["mean"] for _, r in members])
        stds = np.array([100 * r.results["isolated_accuracy"]["std"] for _, r in members])
        ax.errorbar(ns, means, yerr=stds, marker="o", capsize=3, label=name)
    ax.set_xlabel("audio coefficients n (a[1..n])")
    ax.set_ylabel("isolated accuracy (%)")
    ax.legend(fontsize=7)
    return {
        "audio_coefficients.md": files.write_text(out / "audio_coefficients.md", "\n".join(lines)),
        "audio_coefficients.csv": files.write_text(out / "audio_coefficients.csv", table.getvalue()),
        "audio_coefficients.png": files.save_figure(fig, out / "audio_coefficients.png"),
    }


def _timelines(run: SegmentRun, out: Path) -> dict[str, Path]:
    written = {}
    for k in run.folds:
        path = run.path / f"fold{k}" / "predictions.pt"
        if not path.is_file():
            log.warning("%s: no %s; its timeline is left out", run.path, path)
            continue
        predictions = torch.load(path, map_location="cpu", weights_only=True)
        rows = [(f["id"], np.asarray(f["true"]), np.asarray(f["pred"])) for f in predictions["frames"]]
        name = f"timeline_{_slug(run.label)}_fold{k}.png"
        fig = timeline_figure(
            rows, run.classes, FEATURE_RATE_HZ, title=f"{run.label}, fold {k}: test recordings"
        )
        written[name] = files.save_figure(fig, out / name)
    return written


def segment_report(root: Path, out: Path) -> tuple[dict[str, Path], str]:
    """Write the report of every segmentation run under ``root`` into ``out``.

    Returns:
        file name -> path of what was written, and the summary table as Markdown (empty without runs).
    """
    runs = find_segment_runs(root)
    if not runs:
        return {}, ""
    written: dict[str, Path] = {}
    md, table = _summary(runs)
    written["segmentation_table.md"] = files.write_text(out / "segmentation_table.md", md)
    written["segmentation_table.csv"] = files.write_text(out / "segmentation_table.csv", table)
    md_folds, table_folds = _per_fold(runs)
    written["segmentation_folds.md"] = files.write_text(out / "segmentation_folds.md", md_folds)
    written["segmentation_folds.csv"] = files.write_text(out / "segmentation_folds.csv", table_folds)
    for key, what, stem in (
        ("isolated_confusion", "Isolated classification", "isolated_per_class"),
        ("frame_confusion", "Continuous segmentation", "frame_per_class"),
    ):
        tables = _per_class(runs, key, what)
        if tables is not None:
            written[f"{stem}.md"] = files.write_text(out / f"{stem}.md", tables[0])
            written[f"{stem}.csv"] = files.write_text(out / f"{stem}.csv", tables[1])
    written |= _coefficients(runs, out)
    for r in runs:
        for key, kind in (("isolated_confusion", "isolated"), ("frame_confusion", "frames")):
            if key not in r.results:
                continue
            matrix = np.asarray(r.results[key])
            title = f"{r.label}: {kind} confusion (row-normalised, mean over {len(r.folds)} folds)"
            stem = f"confusion_{kind}_{_slug(r.label)}"
            written[f"{stem}.md"] = files.write_text(
                out / f"{stem}.md", _confusion_markdown(matrix, r.classes, title)
            )
            short = [SHORT.get(c, c) for c in r.classes]
            written[f"{stem}.png"] = files.save_figure(
                confusion_figure(matrix, short, title), out / f"{stem}.png"
            )
        written |= _timelines(r, out)
    return written, md
