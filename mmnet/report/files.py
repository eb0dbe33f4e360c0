"""Atomic writes (a killed report leaves the old file or the new one, never half of one), and which task
wrote a run's results."""

from __future__ import annotations

import json
import os
from pathlib import Path

from matplotlib.figure import Figure


def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def write_text(path: Path, text: str) -> Path:
    """Write ``text`` to a temporary file beside ``path``, then rename it over ``path``."""
    path = Path(path)
    tmp = _tmp(path)
    try:
        tmp.write_text(text)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def save_figure(fig: Figure, path: Path, dpi: int = 120) -> Path:
    """Save ``fig`` as PNG to a temporary file beside ``path``, then rename it over ``path``."""
    path = Path(path)
    tmp = _tmp(path)
    try:
        fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight")
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def task_of(results_path: Path) -> str:
    """The task a ``results.json`` belongs to (``categorize`` when it does not say, or is unreadable)."""
    try:
        return str(json.loads(Path(results_path).read_text()).get("task", "categorize"))
    except (json.JSONDecodeError, OSError):
        return "categorize"
