"""A multimodal model's test accuracy with all its modalities, and with each one removed.

Modalities are named and maskable (DESIGN.md): ``forward(batch, modalities=[...])`` runs the model on a
subset, so one trained model answers "how much does the fusion lean on audio?" without retraining.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch


@dataclass(frozen=True)
class AblationRow:
    """One setting: ``name`` (``all`` or ``without <m>``), the ``modalities`` used, per-fold accuracy."""

    name: str
    modalities: tuple[str, ...]
    per_fold: np.ndarray

    @property
    def mean(self) -> float:
        return float(self.per_fold.mean())

    @property
    def std(self) -> float:
        return float(self.per_fold.std(ddof=0))


def _load_best(path: Path) -> torch.nn.Module:
    from mmnet.tasks.categorize.task import CategorizeTask

    return CategorizeTask.load_from_checkpoint(path, map_location="cpu")


def _model_modalities(task: torch.nn.Module) -> list[str]:
    names = (getattr(task, "hparams", {}) or {}).get("model", {}).get("modalities")
    return list(names) if names is not None else list(task.model.modalities)


@torch.no_grad()
def _accuracy(task: torch.nn.Module, batches: Iterable[Mapping], modalities: Sequence[str]) -> float:
    correct = total = 0
    for batch in batches:
        logits = task(batch, modalities=list(modalities))
        correct += int((logits.argmax(dim=-1) == batch["label"]).sum())
        total += len(batch["label"])
    if total == 0:
        raise ValueError("the test batches hold no examples")
    return correct / total


def modality_ablation(
    run_dir: Path | str,
    batches_by_fold: Mapping[int, Iterable[Mapping]],
    modalities: Sequence[str] | None = None,
    load_task: Callable[[Path], torch.nn.Module] | None = None,
) -> list[AblationRow]:
    """Accuracy of each fold's ``best.ckpt`` on its test batches, with all modalities and each one removed.

    Args:
        run_dir: the run folder, holding ``fold<k>/checkpoints/best.ckpt``.
        batches_by_fold: fold -> its test batches (dicts with the modalities and ``label`` ``[B]``); an
            iterable such as a DataLoader, read once per setting.
        modalities: the model's modalities; default those in the first checkpoint's hyper-parameters.
        load_task: path -> model in eval mode with ``forward(batch, modalities=...) -> [B, C]`` logits;
            default ``CategorizeTask.load_from_checkpoint`` on the CPU.

    Returns:
        ``all`` first, then ``without <m>`` for each modality, accuracy in [0, 1] per fold.

    Raises:
        FileNotFoundError: naming the first missing checkpoint.
        ValueError: for no folds, or a model with fewer than two modalities.
    """
    run_dir = Path(run_dir)
    load_task = load_task or _load_best
    if not batches_by_fold:
        raise ValueError(f"modality_ablation of {run_dir}: no folds given")
    paths = {k: run_dir / f"fold{k}" / "checkpoints" / "best.ckpt" for k in batches_by_fold}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"modality ablation needs the best checkpoints; missing {missing[0]}")
    settings: list[tuple[str, tuple[str, ...]]] | None = None
    per_fold: list[list[float]] = []
    for fold, batches in batches_by_fold.items():
        task = load_task(paths[fold])
        task.eval()
        if settings is None:
            names = tuple(modalities) if modalities is not None else tuple(_model_modalities(task))
            if len(names) < 2:
                raise ValueError(f"{run_dir}: a model of modalities {list(names)} has none to remove")
            settings = [("all", names)] + [(f"without {m}", tuple(n for n in names if n != m)) for m in names]
        per_fold.append([_accuracy(task, batches, used) for _, used in settings])
    values = np.array(per_fold)
    return [AblationRow(name, used, values[:, i]) for i, (name, used) in enumerate(settings)]
