"""The report of sorting runs (``task=sort``, paper 001 Secs. 7.1.3 and 7.2), written into ``<dir>/report/``.

- ``sort_table.{md,csv}``: per template and overall, the test instructions, grounding accuracy at
  IoU > 0.5 of the object part and of the place part, and the episodes' success with vision only, with
  listening to every candidate (audio-visual, the paper's) and with early stopping, and the mean
  manipulations per sound episode;
- ``sort_scenes.png`` (the paper's Fig. 10): test scenes with their instruction, the box the robot picked
  in blue and the bowl it placed into in red (audio-visual episodes), successes and failures.

It reads the runs' ``results.json``, ``fold0/episodes.jsonl`` and the scene images.
"""

from __future__ import annotations

import csv
import io
import json
import textwrap
from pathlib import Path

from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from mmnet import files
from mmnet.data.scenes.instructions import TEMPLATES
from mmnet.data.scenes.layout import read_image, read_scenes
from mmnet.report.runs import task_of

FIGURE_SCENES = 8
"""Scenes in ``sort_scenes.png``: half successes, half failures where there are enough of each."""


def _runs(root: Path) -> list[dict]:
    out = []
    for p in sorted(Path(root).rglob("results.json")):
        if task_of(p) == "sort":
            results = json.loads(p.read_text())
            results["path"] = str(p.parent)
            out.append(results)
    return out


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.1f}"


def sort_rows(results: dict) -> list[list[str]]:
    """The table's rows: a header, the 7 templates, visual and sound instructions, and all."""
    g, e = results["grounding"], results["episodes"]
    counts = results.get("test_per_template", {})
    rows = [
        ["instructions", "n", "object IoU>0.5", "place IoU>0.5", "vision only", "audio-visual", "early stop"]
    ]
    strategies = ("vision", "all", "early")
    for t in range(1, len(TEMPLATES) + 1):
        rows.append(
            [
                f"{t}. {TEMPLATES[t - 1]}",
                str(counts.get(str(t), "")),
                _pct(g.get(f"object_t{t}")),
                _pct(g.get(f"place_t{t}")),
                *(_pct(e[s].get(f"success_t{t}")) for s in strategies),
            ]
        )
    for name, key in (("visual expressions", "vision"), ("sound expressions", "sound")):
        success = [_pct(e[s].get(f"success_{key}")) for s in strategies]
        rows.append([name, "", _pct(g.get(f"object_{key}")), "", *success])
    success = [_pct(e[s]["success"]) for s in strategies]
    rows.append(["all", str(g["instructions"]), _pct(g["object"]), _pct(g["place"]), *success])
    return rows


def _markdown(results: dict, rows: list[list[str]]) -> str:
    e = results["episodes"]
    lines = [
        f"Sorting on {results['data']} ({results['test_scenes']} test scenes, {results['test_instructions']} "
        "instructions): grounding accuracy at IoU > 0.5 and episode success (%).",
        "",
        "| " + " | ".join(rows[0]) + " |",
        "|---|" + "---:|" * (len(rows[0]) - 1),
    ]
    for r in rows[1:]:  # a template's slots in code, or markdown would read <content> as a tag
        lines.append("| " + " | ".join(f"`{c}`" if "<" in c else c for c in r) + " |")
    lines += ["", *_sound_summary(results)]
    lines += [
        "",
        f"Manipulations per sound episode: {e['all']['manipulations']:.2f} listening to every candidate, "
        f"{e['early']['manipulations']:.2f} with early stopping (threshold {e['threshold']:.2f}, chosen on "
        "the validation scenes).",
        "",
    ]
    return "\n".join(lines)


def _sound_summary(results: dict) -> list[str]:
    """The sound instructions' success set against what grounding and listening each get right."""
    g, heard = results["grounding"], results["episodes"]["all"]
    if "object_sound" not in g or "recognition" not in heard:
        return []
    expected = g["sound_found_a_bottle"] * g["place_sound"] * heard["recognition"]
    return [
        f"Sound instructions: vision alone {_pct(g['object_sound'])}% (chance among the bottles "
        f"{_pct(g['sound_chance'])}%); listening to every candidate {_pct(heard['success_sound'])}%, against "
        f"{_pct(expected)}% = the grounding's {_pct(g['sound_found_a_bottle'])}% (a bottle found) x "
        f"{_pct(g['place_sound'])}% (the bowl) x {_pct(heard['recognition'])}% (a heard bottle's named "
        "class recognised). Choosing the bottle whose posterior gives the named class the most probability "
        "needs only the right bottle ranked first among 1-3, not every bottle recognised, so it can do "
        "better than that product."
    ]


def _one_per_scene(episodes: list[dict], n: int, shown: set[str]) -> list[dict]:
    """Up to ``n`` episodes of distinct scenes not in ``shown``, sound and visual ones in turn."""
    by_kind = [[e for e in episodes if e["sound"]], [e for e in episodes if not e["sound"]]]
    out, turn = [], 0
    while len(out) < n and any(by_kind):
        pool = by_kind[turn % 2] or by_kind[(turn + 1) % 2]
        e = pool.pop(0)
        if e["scene"] not in shown:
            out.append(e)
            shown.add(e["scene"])
            turn += 1
    return out


def scenes_figure(run_dir: Path, data_root: Path) -> Figure:
    """Fig. 10: test scenes, the instruction, the picked box (blue) and the bowl placed into (red)."""
    logs = [json.loads(line) for line in (run_dir / "fold0" / "episodes.jsonl").read_text().splitlines()]
    logs = [e for e in logs if e["strategy"] == "all"]
    failed = _one_per_scene([e for e in logs if not e["success"]], FIGURE_SCENES // 2, set())
    shown = {e["scene"] for e in failed}
    ok = _one_per_scene([e for e in logs if e["success"]], FIGURE_SCENES - len(failed), shown)
    picked = sorted(failed + ok, key=lambda e: e["instruction"])
    scenes, _ = read_scenes(data_root, on_bad="skip")
    by_id = {s.id: s for s in scenes}
    cols = 4
    rows = max(1, -(-len(picked) // cols))
    fig = Figure(figsize=(4 * cols, 3.6 * rows))
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, e in zip(axes.flat, picked, strict=False):
        ax.imshow(read_image(data_root, by_id[e["scene"]]))
        for box, colour in ((e["chosen_box"], "blue"), (e["place_box"], "red")):
            if box is not None:
                x1, y1, x2, y2 = box
                ax.add_patch(Rectangle((x1, y1), x2 - x1, y2 - y1, fill=False, edgecolor=colour, linewidth=2))
        verdict = "success" if e["success"] else "failure"
        ax.set_title("\n".join(textwrap.wrap(f"{e['text']} ({verdict})", 44)), fontsize=8)
    fig.tight_layout()
    return fig


def sort_report(root: Path, out: Path) -> tuple[dict[str, Path], str]:
    """Write the table and figure of every sorting run under ``root``; returns (files, markdown)."""
    written: dict[str, Path] = {}
    tables = []
    for results in _runs(root):
        run_dir = Path(results["path"])
        rows = sort_rows(results)
        md = _markdown(results, rows)
        stem = "sort_table" if run_dir == root else f"sort_table_{run_dir.name}"
        table = io.StringIO()
        csv.writer(table, lineterminator="\n").writerows(rows)
        written[f"{stem}.md"] = files.write_text(out / f"{stem}.md", md)
        written[f"{stem}.csv"] = files.write_text(out / f"{stem}.csv", table.getvalue())
        figure = "sort_scenes.png" if run_dir == root else f"sort_scenes_{run_dir.name}.png"
        fig = scenes_figure(run_dir, Path(results["data_root"]))
        written[figure] = files.save_figure(fig, out / figure)
        tables.append(md)
    return written, "\n".join(tables)
