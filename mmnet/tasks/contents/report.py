"""Tables of bottle-contents runs (``task=contents``, paper 001), written into ``<dir>/report/``.

- ``contents_table.{md,csv}`` (the paper's Table 2): rows the contents, columns action x model of the
  ``target=content`` runs, accuracy (%) per content on the test examples, and the average row;
- ``content_fill_table.{md,csv}`` (Table 3): per ``target=content_fill`` run, rows the contents, columns
  the fill levels, accuracy (%) of each (content, fill) bottle; the empty bottle is one class.

It reads only the runs' ``results.json``.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from mmnet import files
from mmnet.report.runs import task_of

ACTION_ORDER = ("yaw", "roll", "pitch", "shake", "all")
MODEL_ORDER = ("bigru", "vggish")


def _runs(root: Path) -> list[dict]:
    out = []
    for p in sorted(Path(root).rglob("results.json")):
        if task_of(p) == "contents":
            results = json.loads(p.read_text())
            results["path"] = str(p.parent)
            out.append(results)
    return out


def _column_key(r: dict) -> tuple:
    action, model = r["action"], r["model"]
    return (
        ACTION_ORDER.index(action) if action in ACTION_ORDER else len(ACTION_ORDER),
        MODEL_ORDER.index(model) if model in MODEL_ORDER else len(MODEL_ORDER),
        model,
    )


def _write(out: Path, stem: str, md: str, rows: list[list[str]]) -> dict[str, Path]:
    table = io.StringIO()
    csv.writer(table, lineterminator="\n").writerows(rows)
    return {
        f"{stem}.md": files.write_text(out / f"{stem}.md", md),
        f"{stem}.csv": files.write_text(out / f"{stem}.csv", table.getvalue()),
    }


def _contents_table(runs: list[dict]) -> tuple[str, list[list[str]]]:
    runs = sorted(runs, key=_column_key)
    names = [f"{r['action']} {r['model']}" for r in runs]
    contents = sorted({c for r in runs for c in r["per_content"]})
    lines = [
        "Content accuracy (%) on the test examples per content, per action and model (target=content),",
        "mean over splits; 'all' concatenates one segment of each action. The average row is over contents.",
        "",
        "| content | " + " | ".join(names) + " |",
        "|---|" + "---:|" * len(names),
    ]
    rows = [["content", *names]]
    for c in contents:
        values = [r["per_content"].get(c) for r in runs]
        cells = ["-" if v is None else f"{100 * v:.1f}" for v in values]
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
        rows.append([c, *("" if v is None else f"{100 * v:.2f}" for v in values)])
    averages = [100 * float(np.mean(list(r["per_content"].values()))) for r in runs]
    lines.append("| **average** | " + " | ".join(f"**{a:.1f}**" for a in averages) + " |")
    rows.append(["average", *(f"{a:.2f}" for a in averages)])
    return "\n".join(lines) + "\n", rows


def _fill_table(runs: list[dict]) -> tuple[str, list[list[str]]]:
    lines = [
        "Content x fill accuracy (%) of each bottle (target=content_fill), mean over splits; the empty",
        "bottle is one class whatever its fill.",
        "",
    ]
    rows = [["run", "content", "fill", "accuracy"]]
    for r in sorted(runs, key=_column_key):
        bottles = {tuple(k.rsplit(" ", 1)): v for k, v in r["per_bottle"].items()}
        fills = sorted({f for _, f in bottles if f not in ("None", "0")})
        contents = sorted({c for c, _ in bottles})
        lines += [
            f"**{r['action']} {r['model']}** (accuracy {100 * r['accuracy']['mean']:.1f}%)",
            "",
            "| content | " + " | ".join(fills) + " |",
            "|---|" + "---:|" * len(fills),
        ]
        for c in contents:
            cells = [f"{100 * bottles[(c, f)]:.1f}" if (c, f) in bottles else "-" for f in fills]
            if all(cell == "-" for cell in cells):  # the empty bottle: one class, any fill
                value = next(v for (name, _), v in bottles.items() if name == c)
                cells = [f"{100 * value:.1f}"] * len(fills)
            lines.append(f"| {c} | " + " | ".join(cells) + " |")
        for f in fills:
            mean = np.mean([v for (c, ff), v in bottles.items() if ff == f])
            rows.append([f"{r['action']} {r['model']}", "all", f, f"{100 * mean:.2f}"])
        rows += [
            [f"{r['action']} {r['model']}", c, f, f"{100 * v:.2f}"] for (c, f), v in sorted(bottles.items())
        ]
        per_fill = [
            f"{f}: {100 * np.mean([v for (_, ff), v in bottles.items() if ff == f]):.1f}" for f in fills
        ]
        lines += ["", "Mean per fill level: " + ", ".join(per_fill), ""]
    return "\n".join(lines) + "\n", rows


def contents_report(root: Path, out: Path) -> tuple[dict[str, Path], str]:
    """Write the tables of every contents run under ``root`` into ``out``; returns (files, Table 2 md)."""
    runs = _runs(root)
    written: dict[str, Path] = {}
    md = ""
    content_runs = [r for r in runs if r["target"] == "content"]
    if content_runs:
        md, rows = _contents_table(content_runs)
        written |= _write(out, "contents_table", md, rows)
    fill_runs = [r for r in runs if r["target"] == "content_fill"]
    if fill_runs:
        fill_md, rows = _fill_table(fill_runs)
        written |= _write(out, "content_fill_table", fill_md, rows)
        md = md + "\n" + fill_md
    return written, md
