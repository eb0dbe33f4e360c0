"""The report of class-incremental runs (``task=incremental``): each method's accuracy on the old, the new
and all categories seen after the base training and after each addition, as a table and a figure."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from matplotlib.figure import Figure

from mmnet import files
from mmnet.report.runs import task_of
from mmnet.tasks.categorize.incremental import METHODS

LABELS = {
    "naive": "naive fine-tuning",
    "ncm": "nearest class mean",
    "icarl": "rehearsal + distillation (iCaRL-style)",
    "joint": "joint training (upper bound)",
}
PARTS = ("old", "new", "overall")


def _cell(mean, std) -> str:
    return "-" if mean is None else f"{100 * mean:.1f} ± {100 * std:.1f}"


def _embeddings(folds: list[dict]) -> str:
    """Which embedding nearest class mean used on each fold, with its candidates' validation accuracy."""
    chosen = [
        f"fold {f['fold']}: {e['name']} ("
        + ", ".join(f"{n} {100 * a:.1f}%" for n, a in e["val_accuracy"].items())
        + ")"
        for f in folds
        if (e := f.get("ncm_embedding"))
    ]
    if not chosen:
        return ""
    return (
        "Nearest class mean's embedding, chosen on the base categories' validation objects: "
        + "; ".join(chosen)
        + "."
    )


def _figure(name: str, results: dict) -> Figure:
    fig = Figure(figsize=(12, 3.8))
    axes = fig.subplots(1, 3, sharey=True)
    for ax, part in zip(axes, PARTS, strict=True):
        for m in METHODS:
            values = results["methods"][m][part]
            steps = [k for k, v in enumerate(values) if v is not None]
            style = {"linestyle": "--", "color": "grey"} if m == "joint" else {"marker": "o"}
            ax.plot(steps, [100 * values[k] for k in steps], label=LABELS[m], **style)
        title = {"old": "base categories", "new": "added categories", "overall": "every category seen"}[part]
        ax.set(title=title, xlabel="categories added", xticks=range(len(values)))
    axes[0].set_ylabel("test accuracy (%)")
    axes[0].legend(fontsize=8)
    fig.suptitle(name)
    fig.tight_layout()
    return fig


def incremental_report(root: Path, out: Path) -> tuple[dict[str, Path], str]:
    """``incremental.{md,csv}`` and ``incremental_<run>.png`` for the incremental runs at or under
    ``root``; returns the files and the Markdown table."""
    runs = sorted(p.parent for p in Path(root).rglob("results.json") if task_of(p) == "incremental")
    lines, rows, written = [], [], {}
    for run in runs:
        results = json.loads((run / "results.json").read_text())
        where = run.relative_to(root) if run != Path(root) else run.name
        name = f"{results['model']} on {results['behavior']} ({where})"
        lines += [
            f"## {name}",
            "",
            f"{len(results['base'])} base categories, then {', '.join(results['added'])} one at a time; "
            f"{len(results['folds'])} fold(s), test accuracy (%) mean ± std over folds on the categories "
            f"seen so far (old: the base ones; new: those added). Memory of the rehearsal method: "
            f"{results['memory']} examples.",
            "",
            "| categories added | " + " | ".join(f"{LABELS[m]}: old / new / all" for m in METHODS) + " |",
            "|---:|" + "---|" * len(METHODS),
        ]
        steps = len(results["methods"]["joint"]["overall"])
        for k in range(steps):
            cells = []
            for m in METHODS:
                r = results["methods"][m]
                cells.append(" / ".join(_cell(r[p][k], r[f"{p}_std"][k]) for p in PARTS))
                rows.append([name, m, k, *(r[p][k] for p in PARTS)])
            lines.append(f"| {k} | " + " | ".join(cells) + " |")
        lines += [
            "",
            f"Best incremental method: {LABELS[results['best_incremental']]}, "
            f"{100 * results['gap_to_joint']:.1f} points below joint training after the last addition.",
            "",
            _embeddings(results["folds"]),
            "",
        ]
        png = f"incremental_{results['behavior']}_{results['model']}.png"
        written[png] = files.save_figure(_figure(name, results), out / png)
    if not runs:
        return {}, ""
    table = io.StringIO()
    writer = csv.writer(table, lineterminator="\n")
    writer.writerow(["run", "method", "added", *PARTS])
    writer.writerows(rows)
    text = "\n".join(lines)
    written["incremental.md"] = files.write_text(out / "incremental.md", text)
    written["incremental.csv"] = files.write_text(out / "incremental.csv", table.getvalue())
    return written, text
