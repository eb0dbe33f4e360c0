"""One fold of a neural segmentation model: train with Lightning, select on validation, decode at 120 Hz."""

from __future__ import annotations

from pathlib import Path

import lightning
from omegaconf import DictConfig

from mmnet.data.cereal.datamodule import CerealDataModule, unpool_labels
from mmnet.data.cereal.prepare import PreparedCereal
from mmnet.data.cereal.views import ViewSpec
from mmnet.data.splits import Fold
from mmnet.tasks.folds import model_options
from mmnet.tasks.segment.task import SegmentTask
from mmnet.tasks.trainer import fit_and_select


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


def fit_and_predict(
    cfg: DictConfig, spec: ViewSpec, data: PreparedCereal, fold: Fold, fold_dir: Path
) -> tuple[dict, dict]:
    """Train on the fold's training recordings, keep the best checkpoint by validation frame accuracy,
    decode validation and test; a rerun resumes from ``last.ckpt``. Returns ``({}, {})`` off rank 0."""
    lightning.seed_everything(cfg.seed + fold.index, workers=True, verbose=False)
    datamodule = CerealDataModule(
        data.recordings,
        fold,
        spec,
        data.classes,
        frame_stride=cfg.model.frame_stride,
        batch_size=cfg.data.batch_size,
        num_workers=cfg.data.num_workers,
        pin_memory=cfg.data.pin_memory,
        seed=cfg.seed + fold.index,
    )
    task = SegmentTask(datamodule.spec, model_options(cfg), cfg.optim.lr, cfg.optim.weight_decay)
    _, task = fit_and_select(cfg, task, datamodule, fold_dir)
    if task is None:
        return {}, {}
    return decode_recordings(task, datamodule, "val"), decode_recordings(task, datamodule, "test")
