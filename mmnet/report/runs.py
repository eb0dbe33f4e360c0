"""Find finished runs under a folder and read their outputs.

A run is any folder holding a ``results.json`` (written by :func:`mmnet.run.train`); a sweep is a folder
holding many, at any depth. A run's composed config is ``<run>/.hydra/config.yaml`` when Hydra wrote one;
otherwise its behavior, model and data names come from ``results.json``.
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from mmnet.data.cy101.behaviors import BEHAVIORS

BEHAVIOR_ORDER: tuple[str, ...] = tuple(BEHAVIORS)
"""Table rows in the paper's order: press, grasp, hold, lift, drop, poke, push, shake, tap, look."""

MODEL_ORDER: tuple[str, ...] = ("vision", "audio", "haptic", "fusion")
"""Table columns in the paper's order; other models follow, sorted by name."""


@dataclass(frozen=True)
class Run:
    """One finished run.

    Attributes:
        path: the run folder.
        behavior: the behavior's paper name (``shake``).
        model: ``model.name`` (``vision``, ``fusion`` ...).
        data: ``data.name``.
        modalities: ``model.modalities``; ``None`` when the run has no ``.hydra/config.yaml``.
        fusion: ``model.fusion.name`` when the config names one.
        setting: how a fusion model was trained, when the config says: its ``model.schedule`` and, where
            a learned fusion layer is trained (schedules ``joint`` and ``staged``), its
            ``model.fusion.depth`` (``joint, depth 0``; ``late``).
        results: the parsed ``results.json``.
        label: the run's column name in tables and legends: ``model``, or ``model (variant)`` where
            several runs of one model share a behavior (see :func:`find_runs`).
    """

    path: Path
    behavior: str
    model: str
    data: str
    modalities: tuple[str, ...] | None
    fusion: str | None
    setting: str | None
    results: dict = field(repr=False, compare=False)
    label: str = ""

    @property
    def classes(self) -> list[str]:
        return list(self.results["classes"])

    @property
    def folds(self) -> list[int]:
        """Fold indices in ``results.json`` order."""
        return [int(f["fold"]) for f in self.results["folds"]]

    @property
    def is_multimodal(self) -> bool:
        return self.modalities is not None and len(self.modalities) > 1

    def predictions_path(self, fold: int) -> Path:
        return self.path / f"fold{fold}" / "predictions.pt"

    def checkpoint_path(self, fold: int) -> Path:
        return self.path / f"fold{fold}" / "checkpoints" / "best.ckpt"

    def predictions(self, fold: int) -> dict:
        """``fold<k>/predictions.pt``: see :func:`load_predictions`."""
        return load_predictions(self.predictions_path(fold))


def load_predictions(path: Path) -> dict:
    """One fold's test predictions.

    Returns:
        ``classes`` list[str], ``objects`` list[str] ``[N]``, ``executions`` list[int] ``[N]``,
        ``recording_ids`` list[str] ``[N]``, ``labels`` int64 ``[N]``, ``probs`` float ``[N, C]``,
        ``probs_over_time`` float ``[N, S, C]`` (inputs truncated to the first 10%, 20%, ... of the
        interaction) and ``time_s`` float ``[S]`` (seconds of interaction at each step).

    Raises:
        FileNotFoundError: naming ``path`` when it does not exist.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no predictions file {path}")
    return torch.load(path, map_location="cpu", weights_only=True)


def _read_run(path: Path) -> Run:
    results_path = path / "results.json"
    try:
        results = json.loads(results_path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{results_path} is not valid JSON: {error}") from error
    missing = [k for k in ("classes", "folds", "accuracy", "macro_f1") if k not in results]
    if missing:
        raise ValueError(f"{results_path} lacks the key(s) {missing}")
    config_path = path / ".hydra" / "config.yaml"
    cfg = OmegaConf.load(config_path) if config_path.is_file() else None

    def pick(key: str, fallback: str | None) -> str | None:
        value = OmegaConf.select(cfg, key, default=None) if cfg is not None else None
        return str(value) if value is not None else fallback

    modalities = OmegaConf.select(cfg, "model.modalities", default=None) if cfg is not None else None
    schedule, depth = pick("model.schedule", None), pick("model.fusion.depth", None)
    setting = schedule
    if schedule is not None and schedule != "late" and depth is not None:
        setting = f"{schedule}, depth {depth}"
    return Run(
        path=path,
        behavior=pick("behavior.name", results.get("behavior")) or "unknown",
        model=pick("model.name", results.get("model")) or "unknown",
        data=pick("data.name", results.get("data")) or "unknown",
        modalities=tuple(str(m) for m in modalities) if modalities is not None else None,
        fusion=pick("model.fusion.name", None),
        setting=setting,
        results=results,
    )


def _with_labels(runs: list[Run], root: Path) -> list[Run]:
    """Label runs by model name; where one model has several runs on a behavior, add what tells them apart
    (the fusion, the training schedule and fusion depth, the data, the folder name, in that order), for
    every run of that model so columns align."""
    by_model: dict[str, list[Run]] = defaultdict(list)
    for r in runs:
        by_model[r.model].append(r)
    labels: dict[Path, str] = {}
    for model, group in by_model.items():
        if len({r.behavior for r in group}) == len(group):
            labels.update({r.path: model for r in group})
            continue
        candidates = (
            [r.fusion for r in group],
            [r.setting for r in group],
            [r.data for r in group],
            [r.path.name for r in group],
        )
        variants = next(
            (
                v
                for v in candidates
                if None not in v and len(set(zip(v, (r.behavior for r in group), strict=True))) == len(v)
            ),
            [str(r.path.relative_to(root)) for r in group],
        )
        labels.update({r.path: f"{model} ({v})" for r, v in zip(group, variants, strict=True)})
    return [replace(r, label=labels[r.path]) for r in runs]


def run_data_config(run_dir: Path | str) -> DictConfig:
    """The run's ``.hydra/config.yaml``, with relative data and cache paths made absolute.

    Training resolves ``data.root`` and ``cache_dir`` against the folder it was launched from, which Hydra
    records as ``hydra.runtime.cwd`` in ``.hydra/hydra.yaml``; without it, the current folder is used.

    Raises:
        FileNotFoundError: naming the missing config, or the data root of non-synthetic data.
    """
    run_dir = Path(run_dir)
    path = run_dir / ".hydra" / "config.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir} has no {path.relative_to(run_dir)}: cannot rebuild its data")
    cfg = OmegaConf.load(path)
    hydra_yaml = run_dir / ".hydra" / "hydra.yaml"
    launch = (
        OmegaConf.select(OmegaConf.load(hydra_yaml), "hydra.runtime.cwd") if hydra_yaml.is_file() else None
    )
    base = Path(launch) if launch else Path.cwd()
    for key in ("data.root", "cache_dir"):
        value = Path(str(OmegaConf.select(cfg, key)))
        OmegaConf.update(cfg, key, str(value if value.is_absolute() else base / value))
    OmegaConf.update(cfg, "output_dir", str(run_dir))
    OmegaConf.update(cfg, "progress", False)
    if cfg.data.generate is None and not Path(cfg.data.root).is_dir():
        raise FileNotFoundError(f"the data of {run_dir} is not at data.root={cfg.data.root} (from {path})")
    return cfg


def task_of(results_path: Path) -> str:
    """The task a ``results.json`` belongs to (``categorize`` when it does not say, or is unreadable)."""
    try:
        return str(json.loads(Path(results_path).read_text()).get("task", "categorize"))
    except (json.JSONDecodeError, OSError):
        return "categorize"


def find_runs(root: Path | str) -> list[Run]:
    """Every categorization run at or under ``root`` (a run folder or a sweep), sorted by behavior then
    model (segmentation and contents runs have their own reports).

    Raises:
        FileNotFoundError: naming ``root`` when it does not exist or holds no ``results.json``.
        ValueError: naming the file, for a ``results.json`` that is not a run's results.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"run folder {root} does not exist")
    paths = sorted(p.parent for p in root.rglob("results.json") if task_of(p) == "categorize")
    if not paths:
        raise FileNotFoundError(
            f"no categorization results.json at or under {root}: is it a finished run or sweep?"
        )
    runs = _with_labels([_read_run(p) for p in paths], root)
    return sorted(runs, key=lambda r: (behavior_key(r.behavior), model_key(r.model), r.label))


RUN_ROOTS: tuple[str, ...] = ("outputs", "multirun")
"""Where ``train.py`` writes runs (``hydra.run.dir``) and sweeps (``hydra.sweep.dir``), relative to the
folder it runs in (``conf/train.yaml``)."""


def newest_run(roots: Sequence[Path | str] = RUN_ROOTS) -> Path:
    """The run or sweep whose results were written last under ``roots``: the folder of the newest
    ``results.json`` (by modification time), or the sweep holding it when it is a job of a multirun
    (``.hydra/hydra.yaml`` says so): the nearest folder above it with Hydra's ``multirun.yaml``, else its
    parent (an Optuna search's folder, which has none). What ``python evaluate.py`` reports on when it is
    not given ``run_dir``; a sweep still running is reported as far as it has gone.

    Raises:
        FileNotFoundError: naming ``roots`` when none of them holds a ``results.json``.
    """
    found = [(p, root) for root in map(Path, roots) if root.is_dir() for p in root.rglob("results.json")]
    if not found:
        raise FileNotFoundError(
            f"no results.json under {' or '.join(f'{r}/' for r in map(str, roots))} here: give the run or "
            "sweep folder to report on (run_dir=...)"
        )
    results, root = max(found, key=lambda pair: pair[0].stat().st_mtime)
    run = results.parent
    hydra = run / ".hydra" / "hydra.yaml"
    if not hydra.is_file() or OmegaConf.select(OmegaConf.load(hydra), "hydra.mode") != "MULTIRUN":
        return run
    above = run.relative_to(root).parents[:-1]  # the folders between root and the run, root excluded
    return next((root / f for f in above if (root / f / "multirun.yaml").is_file()), run.parent)


def behavior_key(name: str) -> tuple[int, str]:
    """Sort key: the paper's behaviors in its order, then others by name."""
    return (BEHAVIOR_ORDER.index(name), "") if name in BEHAVIOR_ORDER else (len(BEHAVIOR_ORDER), name)


def model_key(name: str) -> tuple[int, str]:
    """Sort key: vision, audio, haptic, fusion, then others by name."""
    return (MODEL_ORDER.index(name), "") if name in MODEL_ORDER else (len(MODEL_ORDER), name)


def behaviors_of(runs: list[Run]) -> list[str]:
    return sorted({r.behavior for r in runs}, key=behavior_key)


def labels_of(runs: list[Run]) -> list[str]:
    """Column labels in table order (by model, then label)."""
    return [label for _, label in sorted({(model_key(r.model), r.label) for r in runs})]
