"""One fold of a neural segmentation model: train with Lightning (``model.restarts`` times), select on
validation, decode at 120 Hz."""

from __future__ import annotations

import logging
from pathlib import Path

import lightning
import numpy as np
from omegaconf import DictConfig

from mmnet.data.cereal.datamodule import CerealDataModule, unpool_labels
from mmnet.data.cereal.prepare import PreparedCereal
from mmnet.data.cereal.views import ViewSpec
from mmnet.data.splits import Fold
from mmnet.errors import ConfigError
from mmnet.files import write_json
from mmnet.metrics.segmentation import edit_score
from mmnet.tasks.folds import model_options
from mmnet.tasks.segment.task import SegmentTask
from mmnet.tasks.trainer import fit_and_select

log = logging.getLogger(__name__)


def decode_recordings(task: SegmentTask, datamodule: CerealDataModule, split: str) -> dict:
    """Per recording of ``split``: true and predicted 120 Hz frame labels (``predictions.pt`` format)."""
    task.eval()
    recordings = {r.id: r for r in datamodule.recordings[split]}
    frames = []
    for batch in datamodule.loader(split, shuffle=False):
        batch = {k: v.to(task.device) if hasattr(v, "to") else v for k, v in batch.items()}
        pred = task.decode(batch).cpu().numpy()
        for b, rid in enumerate(batch["id"]):
            r = recordings[rid]
            n = int(batch["lengths"][b])
            full = unpool_labels(pred[b, :n], datamodule.stride, len(r))
            frames.append(
                {"id": r.id, "subject": r.subject, "times_s": r.times_s, "true": r.labels, "pred": full}
            )
    return {"classes": task.classes, "frames": frames, "isolated": None}


def validation_score(predictions: dict, supervision: str) -> float:
    """What picks a restart, the checkpoint's own criterion on the decoded validation recordings: the mean
    edit score of each recording's label runs against its transcript (garbage included) under transcript
    supervision, which reads no boundary; the frame accuracy over all their frames under frame labels."""
    frames = predictions["frames"]
    if not frames:
        raise ValueError("no validation recordings to choose a restart on")
    if supervision == "transcript":
        return float(np.mean([edit_score(f["pred"], f["true"]) for f in frames]))
    hits = sum(int((np.asarray(f["pred"]) == np.asarray(f["true"])).sum()) for f in frames)
    return hits / sum(len(f["true"]) for f in frames)


def _fit_restart(cfg: DictConfig, spec: ViewSpec, data: PreparedCereal, fold: Fold, seed: int, out: Path):
    lightning.seed_everything(seed, workers=True, verbose=False)
    datamodule = CerealDataModule(
        data.recordings,
        fold,
        spec,
        data.classes,
        frame_stride=cfg.model.frame_stride,
        batch_size=cfg.data.batch_size,
        num_workers=cfg.data.num_workers,
        pin_memory=cfg.data.pin_memory,
        seed=seed,
    )
    task = SegmentTask(datamodule.spec, model_options(cfg), cfg.optim.lr, cfg.optim.weight_decay)
    _, task = fit_and_select(cfg, task, datamodule, out)
    return task, datamodule


def fit_and_predict(
    cfg: DictConfig, spec: ViewSpec, data: PreparedCereal, fold: Fold, fold_dir: Path
) -> tuple[dict, dict]:
    """Train on the fold's training recordings, keep the best checkpoint on the validation recordings,
    decode validation and test; a rerun resumes from ``last.ckpt``. Returns ``({}, {})`` off rank 0.

    With ``model.restarts`` R > 1, restart ``r`` trains in ``fold<k>/restart<r>/`` from seed ``seed + fold +
    1000 r`` and the one with the best :func:`validation_score` is tested; ``fold<k>/restarts.json``
    records each restart's score and the choice. Finished restarts are reused by a rerun.
    """
    restarts = int(cfg.model.get("restarts", 1))
    if restarts < 1:
        raise ConfigError(f"model.restarts={restarts}: expected a positive number of trainings per fold")
    supervision = cfg.model.supervision
    base = cfg.seed + fold.index
    if restarts == 1:
        task, datamodule = _fit_restart(cfg, spec, data, fold, base, fold_dir)
        if task is None:
            return {}, {}
        return decode_recordings(task, datamodule, "val"), decode_recordings(task, datamodule, "test")
    scores, best = [], None
    for r in range(restarts):
        task, datamodule = _fit_restart(cfg, spec, data, fold, base + 1000 * r, fold_dir / f"restart{r}")
        if task is None:
            return {}, {}
        val = decode_recordings(task, datamodule, "val")
        scores.append(validation_score(val, supervision))
        if best is None or scores[-1] > scores[best[0]]:
            best = (r, task, datamodule, val)
        log.info("fold %d restart %d: validation score %.3f", fold.index, r, scores[-1])
    chosen, task, datamodule, val = best
    write_json(
        fold_dir / "restarts.json",
        {
            "criterion": "transcript edit" if supervision == "transcript" else "frame accuracy",
            "scores": scores,
            "chosen": chosen,
        },
    )
    return val, decode_recordings(task, datamodule, "test")
