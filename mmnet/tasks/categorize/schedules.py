"""How the multimodal classifier is trained (paper 002's claim that one jointly trained network beats
separately trained modality networks whose outputs are combined).

- ``joint`` (the paper's, the default): encoders and fusion trained together, end to end.
- ``staged``: each modality network (its encoder and a linear classifier) trained alone on the fold, each
  selected on the validation objects; then their weights go into the multimodal network, frozen
  (`CategorizeTask` ``frozen=True``), and only the fusion layer trains.
- ``late``: the same separately trained modality networks, their class probabilities combined without
  further training (the mean over modalities, `mmnet.models.fusion.LateFusion`).

Each modality network of a fold trains in ``fold<k>/modality_<name>/`` with its own checkpoints, so a
killed fold resumes what it had.
"""

from __future__ import annotations

from collections.abc import Mapping

from mmnet.errors import ConfigError
from mmnet.tasks.categorize.task import CategorizeTask

SCHEDULES = ("joint", "staged", "late")
STAGED_FUSIONS = ("learned", "late")
"""Fusions with one classifier head per modality, which the staged schedule fills."""


def modality_model(model: Mapping, modality: str) -> dict:
    """The model options of one modality's own network: its encoder and a linear classifier."""
    return {**model, "modalities": [modality], "fusion": {"name": "single"}}


def fusion_model(model: Mapping, schedule: str) -> dict:
    """The multimodal network's options for ``schedule``: ``late`` combines the modality networks'
    probabilities by their mean; the others keep the configured fusion."""
    if schedule not in SCHEDULES:
        raise ConfigError(f"model.schedule={schedule!r}: expected one of {SCHEDULES}")
    if schedule == "late":
        return {**model, "fusion": {"name": "late", "combine": "mean"}}
    fusion = (model.get("fusion") or {}).get("name", "learned")
    if schedule == "staged" and fusion not in STAGED_FUSIONS:
        raise ConfigError(
            f"model.schedule=staged puts each modality network's classifier into the fusion: it needs a "
            f"fusion with one head per modality ({' or '.join(STAGED_FUSIONS)}), not model.fusion={fusion}"
        )
    return dict(model)


def take_modality_networks(task: CategorizeTask, networks: Mapping[str, CategorizeTask]) -> None:
    """Copy each trained modality network's encoder and classifier into ``task``'s encoder and fusion
    head of that modality."""
    heads = task.model.fusion.heads
    for modality, network in networks.items():
        task.model.encoders[modality].load_state_dict(network.model.encoders[modality].state_dict())
        heads[modality].load_state_dict(network.model.fusion.heads[modality].state_dict())
