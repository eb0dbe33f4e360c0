"""Class-incremental categorization (``python train.py experiment=incremental``, paper 002's future work).

Each object fold trains on ``base`` of the categories (their training objects only, the checkpoint
selected on their validation objects), then adds the others one at a time, never retraining from
scratch; which categories come later is a seeded draw, the same on every fold. After the base and after
each addition every method is tested on the test objects of the categories seen so far: accuracy on the
base (old) categories, on the added (new) ones, and overall. The methods:

- ``naive``: fine-tune the network on the new category's training objects alone (the forgetting baseline);
- ``ncm``: nearest class mean on the base network's fused embedding (`fused_embedding`: each
  modality's encoder output L2-normalised, concatenated, normalised again; ``centred`` first subtracts
  each modality's mean over the base training rows, as SimpleShot's CL2N, Wang et al. 2019). Which of
  the two (`EMBEDDINGS`) is chosen by nearest class mean's accuracy on the base categories' validation
  objects. A new category's mean comes from its training objects, with no gradient step, so the old
  categories' means never change;
- ``icarl``: fine-tune on the new category plus a bounded memory of old examples (``memory`` in all,
  chosen by herding, Rebuffi et al. 2017), with distillation of the previous network's probabilities
  over the old categories (temperature ``distill_temperature``);
- ``joint``: the network trained on every category at once, the upper bound (tested on the categories
  seen so far, as the others are): the categorization job's fold itself, from the same seed, so that
  its accuracy over all categories is that run's.

The network's unseen categories are masked out of its logits (a head that grows one output per
category). Writes ``fold<k>/incremental.json`` and, in ``results.json``, each method's accuracies per
step, mean over folds; ``python evaluate.py`` draws them (`mmnet.tasks.categorize.incremental_report`).
"""

from __future__ import annotations

import logging
from pathlib import Path

import lightning
import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader

from mmnet.data.cy101.datamodule import ExplorationDataModule, FeatureDataset
from mmnet.data.splits import Fold
from mmnet.errors import ConfigError
from mmnet.files import write_json
from mmnet.tasks.categorize.job import CategorizeJob
from mmnet.tasks.categorize.task import CategorizeTask
from mmnet.tasks.folds import model_options
from mmnet.tasks.trainer import fit_and_select

log = logging.getLogger(__name__)

METHODS = ("naive", "ncm", "icarl", "joint")
MASKED = -1e9
"""The logit of a category the network has not met yet."""


def category_mask(n_classes: int, seen) -> torch.Tensor:
    """bool ``[n_classes]``, True for the category indices ``seen``."""
    mask = torch.zeros(n_classes, dtype=torch.bool)
    mask[list(seen)] = True
    return mask


def masked(logits: torch.Tensor, seen: torch.Tensor) -> torch.Tensor:
    """``logits`` ``[B, C]`` with the categories not ``seen`` (bool ``[C]``) set to `MASKED`."""
    return logits.masked_fill(~seen, MASKED)


class IncrementalTask(CategorizeTask):
    """`CategorizeTask` over the categories seen so far, with optional distillation of a teacher.

    Args:
        spec, model, lr, weight_decay, label_smoothing, frozen: `CategorizeTask`'s.
        seen: the category indices the network has met; the others' logits are `MASKED`.
        distill_weight, distill_temperature: the distillation term, ``weight * T^2 * KL(teacher || self)``
            over the teacher's seen categories at temperature ``T``, while a teacher is set (`teach`).
    """

    def __init__(
        self,
        spec,
        model,
        lr: float = 1e-4,
        weight_decay: float = 0.0,
        label_smoothing: float = 0.0,
        frozen: bool = False,
        seen: list[int] = (),
        distill_weight: float = 1.0,
        distill_temperature: float = 2.0,
    ) -> None:
        super().__init__(spec, model, lr, weight_decay, label_smoothing, frozen)
        self.register_buffer("seen", category_mask(len(self.spec.classes), seen))
        self._teacher: list[IncrementalTask] = []  # a list: not a submodule, not in the checkpoint

    def see(self, category: int) -> None:
        self.seen[category] = True

    def teach(self, teacher: IncrementalTask | None) -> None:
        """Distil ``teacher`` (frozen, eval mode) while training; None stops."""
        self._teacher = [] if teacher is None else [teacher.eval().requires_grad_(False)]

    def forward(self, batch: dict, modalities=None, features=None) -> torch.Tensor:
        return masked(super().forward(batch, modalities, features), self.seen)

    def evaluate(self, batch: dict, stage: str):
        logits = self(batch)
        loss = F.cross_entropy(logits, batch["label"], label_smoothing=self.hparams.label_smoothing)
        if self._teacher and stage == "train":
            teacher = self._teacher[0]
            old, t = teacher.seen, self.hparams.distill_temperature
            with torch.no_grad():
                target = F.softmax(teacher(batch)[:, old] / t, dim=-1)
            log_student = F.log_softmax(logits[:, old] / t, dim=-1)
            distill = F.kl_div(log_student, target, reduction="batchmean") * t * t
            loss = loss + self.hparams.distill_weight * distill
        return loss, logits.detach(), batch["label"], len(batch["label"])

    def clone(self) -> IncrementalTask:
        """A copy of the network and what it has seen, attached to no trainer."""
        twin = IncrementalTask(**self.hparams)
        twin.load_state_dict(self.state_dict())
        return twin.train(self.training)

    @torch.no_grad()
    def encode(self, batch: dict) -> dict[str, torch.Tensor]:
        """Each modality's encoder output ``[B, D_m]``, in the model's modality order."""
        parts = self.model.encode(batch)
        return {m: parts[m] for m in self.model.modalities if m in parts}


EMBEDDINGS = ("normalised", "centred")
"""The fused embeddings nearest class mean may use, in the order a tie is broken."""


def fused_embedding(parts: dict[str, np.ndarray], centres: dict[str, np.ndarray] | None = None) -> np.ndarray:
    """``[N, D]``: each modality's ``[N, D_m]`` encoder output, minus its ``centres[m]`` ``[D_m]`` when
    given, L2-normalised, concatenated in ``parts``' order, and normalised again."""

    def unit(x: np.ndarray) -> np.ndarray:
        return x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-12)

    shifted = [x - (0.0 if centres is None else centres[m]) for m, x in parts.items()]
    return unit(np.concatenate([unit(x) for x in shifted], axis=1))


def herding(embeddings: np.ndarray, m: int) -> np.ndarray:
    """iCaRL's exemplar choice: ``m`` rows of ``embeddings`` ``[n, D]`` picked one by one so that the mean
    of those picked stays closest to the mean of all (indices, in the order picked)."""
    mean = embeddings.mean(axis=0)
    picked: list[int] = []
    total = np.zeros_like(mean)
    for k in range(1, min(m, len(embeddings)) + 1):
        distance = np.linalg.norm(mean - (total + embeddings) / k, axis=1)
        distance[picked] = np.inf
        best = int(np.argmin(distance))
        picked.append(best)
        total += embeddings[best]
    return np.array(picked, dtype=np.int64)


class ExemplarMemory:
    """Training rows of the old categories, at most ``capacity`` in all, shared equally among them
    (``capacity // categories`` each: a category's first exemplars by herding are kept when it shrinks)."""

    def __init__(self, capacity: int) -> None:
        if capacity < 0:
            raise ValueError(f"memory capacity must be >= 0, got {capacity}")
        self.capacity = capacity
        self.by_category: dict[int, np.ndarray] = {}

    def add(self, category: int, rows: np.ndarray, embeddings: np.ndarray) -> None:
        """Remember ``category``'s rows chosen by herding on their ``embeddings``, shrinking the others."""
        self.by_category[category] = rows[herding(embeddings, self.capacity)]
        each = self.capacity // len(self.by_category)
        self.by_category = {c: r[:each] for c, r in self.by_category.items()}

    def rows(self) -> np.ndarray:
        kept = [r for r in self.by_category.values() if len(r)]
        return np.sort(np.concatenate(kept)) if kept else np.zeros(0, np.int64)


class NearestClassMean:
    """Nearest class mean on L2-normalised embeddings (cosine similarity to each category's mean)."""

    def __init__(self) -> None:
        self.means: dict[int, np.ndarray] = {}

    def add(self, category: int, embeddings: np.ndarray) -> None:
        mean = embeddings.mean(axis=0)
        self.means[category] = mean / max(np.linalg.norm(mean), 1e-12)

    def predict(self, embeddings: np.ndarray) -> np.ndarray:
        categories = sorted(self.means)
        scores = embeddings @ np.stack([self.means[c] for c in categories]).T
        return np.array(categories)[scores.argmax(axis=1)]


def choose_embedding(
    train: dict[int, dict[str, np.ndarray]], val: dict[int, dict[str, np.ndarray]]
) -> tuple[str, dict[str, np.ndarray] | None, dict[str, float]]:
    """The `EMBEDDINGS` entry under which nearest class mean, with means from the ``train`` encoder
    outputs (category -> modality -> ``[n, D_m]``), classifies the ``val`` ones best.

    Returns the name, the centres it subtracts (the mean of every ``train`` row, each modality; None for
    ``normalised``) and each candidate's validation accuracy."""
    categories = sorted(val)
    modalities = list(train[categories[0]])
    centres = {m: np.concatenate([train[c][m] for c in train]).mean(axis=0) for m in modalities}
    truth = np.concatenate([np.full(len(next(iter(val[c].values()))), c) for c in categories])
    accuracy = {}
    for name in EMBEDDINGS:
        shift = centres if name == "centred" else None
        ncm = NearestClassMean()
        for c, parts in train.items():
            ncm.add(c, fused_embedding(parts, shift))
        queries = np.concatenate([fused_embedding(val[c], shift) for c in categories])
        accuracy[name] = float((ncm.predict(queries) == truth).mean())
    best = max(EMBEDDINGS, key=accuracy.get)  # the first of equals
    return best, centres if best == "centred" else None, accuracy


def split_categories(n_classes: int, base: int, seed: int) -> tuple[list[int], list[int]]:
    """The base categories (sorted) and the later ones in the order they are added: a seeded draw."""
    if not 1 <= base < n_classes:
        raise ConfigError(f"task.incremental.base must be in 1..{n_classes - 1}, got {base}")
    order = np.random.default_rng(seed).permutation(n_classes)
    return sorted(int(c) for c in order[:base]), [int(c) for c in order[base:]]


class IncrementalJob(CategorizeJob):
    """The folds of class-incremental learning on one behavior (see the module docstring)."""

    name = "incremental"

    def prepare(self, run_dir: Path) -> list[int]:
        if self.is_svm:
            raise ConfigError("task=incremental trains networks: pick a network model, not model=svm")
        return super().prepare(run_dir)

    def run_fold(self, index: int, fold_dir: Path) -> dict | None:
        cfg, settings = self.cfg, self.cfg.task.incremental
        fold = next(f for f in self.data.folds if f.index == index)
        labels = np.asarray(self.data.features.labels)
        classes = list(self.data.features.classes)
        base, added = split_categories(len(classes), settings.base, settings.order_seed)
        lightning.seed_everything(cfg.seed + index, workers=True, verbose=False)
        of = {split: getattr(fold, split) for split in ("train", "val", "test")}
        base_fold = Fold(
            index,
            *(of[s][np.isin(labels[of[s]], base)] for s in ("train", "val")),
            of["test"],
            fold.train_groups,
            fold.val_groups,
            fold.test_groups,
        )
        datamodule = self._datamodule(base_fold, self.modalities)
        options = model_options(cfg) | {"modalities": self.modalities}
        options.pop("schedule", None)
        task = IncrementalTask(
            datamodule.spec,
            options,
            lr=cfg.optim.lr,
            weight_decay=cfg.optim.weight_decay,
            label_smoothing=cfg.optim.label_smoothing,
            seen=base,
            distill_weight=settings.distill_weight,
            distill_temperature=settings.distill_temperature,
        )
        _, task = fit_and_select(cfg, task, datamodule, fold_dir / "base")
        # joint training is the categorization job's own fold, from the same seed: the same network
        lightning.seed_everything(cfg.seed + index, workers=True, verbose=False)
        every = self._datamodule(fold, self.modalities)
        _, joint = fit_and_select(cfg, self._task(every.spec, options), every, fold_dir / "joint")
        if task is None or joint is None:
            return None
        steps, embedding = self._steps(task, joint, every, datamodule, base, added, of, labels)
        metrics = {
            "fold": index,
            "classes": classes,
            "base": [classes[c] for c in base],
            "added": [classes[c] for c in added],
            "memory": int(settings.memory),
            "steps": steps,
            "ncm_embedding": embedding,
            "test_objects": list(fold.test_groups),
        }
        write_json(fold_dir / "incremental.json", metrics)
        log.info(
            "fold %d after %d additions: %s",
            index,
            len(added),
            ", ".join(f"{m} {100 * steps[m][-1]['overall']:.1f}%" for m in METHODS),
        )
        return metrics

    def _steps(self, base_task, joint, every, datamodule, base, added, rows, labels) -> tuple[dict, dict]:
        """Each method's accuracies (old, new, overall) after the base and after each addition, and
        nearest class mean's embedding (``name``, and ``val_accuracy`` of each candidate).

        ``joint`` is the network trained on every category; ``every``'s statistics (of all the training
        rows) normalise its inputs. The others' inputs are normalised with the base training rows'
        (``datamodule``), as they were trained."""
        settings = self.cfg.task.incremental

        def loader(rows_: np.ndarray, shuffle: bool = False) -> DataLoader:
            return self._loader(datamodule, rows_, shuffle)

        train_of = {c: rows["train"][labels[rows["train"]] == c] for c in [*base, *added]}
        naive, icarl = base_task.clone(), base_task.clone()
        encoded = {c: _encode(base_task, loader(train_of[c])) for c in base}
        validation = {c: _encode(base_task, loader(rows["val"][labels[rows["val"]] == c])) for c in base}
        embedding, centres, val_accuracy = choose_embedding(encoded, validation)
        log.info(
            "nearest class mean on the %s embedding (base validation accuracy: %s)",
            embedding,
            ", ".join(f"{name} {100 * a:.1f}%" for name, a in val_accuracy.items()),
        )

        def embed(task: IncrementalTask, rows_: np.ndarray) -> np.ndarray:
            return fused_embedding(_encode(task, loader(rows_)), centres)

        ncm = NearestClassMean()
        memory = ExemplarMemory(int(settings.memory))
        for c in base:
            ncm.add(c, fused_embedding(encoded[c], centres))
            memory.add(c, train_of[c], fused_embedding(encoded[c]))
        steps = {m: [] for m in METHODS}
        seen = list(base)
        for step in range(len(added) + 1):
            if step:
                c = added[step - 1]
                seen.append(c)
                naive.see(c)
                self._fine_tune(naive, loader(train_of[c], True))
                ncm.add(c, embed(base_task, train_of[c]))
                teacher = icarl.clone()
                icarl.see(c)
                icarl.teach(teacher)
                self._fine_tune(icarl, loader(np.union1d(train_of[c], memory.rows()), True))
                icarl.teach(None)
                memory.add(c, train_of[c], fused_embedding(_encode(icarl, loader(train_of[c]))))
            test = rows["test"][np.isin(labels[rows["test"]], seen)]
            truth = labels[test]
            predicted = {
                "naive": _classify(naive, loader(test)),
                "ncm": ncm.predict(embed(base_task, test)),
                "icarl": _classify(icarl, loader(test)),
                "joint": _classify(joint, self._loader(every, test, False), seen),
            }
            old = np.isin(truth, base)
            for m, p in predicted.items():
                right = p == truth
                steps[m].append(
                    {
                        "categories": len(seen),
                        "old": float(right[old].mean()),
                        "new": float(right[~old].mean()) if (~old).any() else None,
                        "overall": float(right.mean()),
                    }
                )
        return steps, {"name": embedding, "val_accuracy": val_accuracy}

    def results(self, per_fold: list[dict]) -> dict:
        """Each method's old, new and overall accuracy per step, mean and std over folds, and the gap
        between joint training and the best incremental method after the last addition."""
        methods = {}
        for m in METHODS:
            methods[m] = {}
            for key in ("old", "new", "overall"):
                table = np.array(
                    [[np.nan if s[key] is None else s[key] for s in f["steps"][m]] for f in per_fold]
                )
                with np.errstate(invalid="ignore"):
                    mean, std = table.mean(axis=0), table.std(axis=0)
                methods[m][key] = [None if np.isnan(v) else float(v) for v in mean]
                methods[m][f"{key}_std"] = [None if np.isnan(v) else float(v) for v in std]
        final = {m: methods[m]["overall"][-1] for m in METHODS}
        best = max(("naive", "ncm", "icarl"), key=final.get)
        return {
            "classes": self.data.features.classes,
            "base": per_fold[0]["base"],
            "added": per_fold[0]["added"],
            "memory": per_fold[0]["memory"],
            "methods": methods,
            "best_incremental": best,
            "gap_to_joint": final["joint"] - final[best],
            "folds": per_fold,
            "behavior": self.data.behavior.name,
            "model": self.cfg.model.name,
            "data": self.cfg.data.name,
        }

    def describe(self, results: dict) -> str:
        final = ", ".join(f"{m} {100 * results['methods'][m]['overall'][-1]:.1f}%" for m in METHODS)
        return (
            f"incremental {self.cfg.model.name} on {self.data.behavior.name}, after "
            f"{len(results['added'])} additions: {final}; best incremental ({results['best_incremental']}) "
            f"{100 * results['gap_to_joint']:.1f} points below joint"
        )

    def _loader(self, datamodule: ExplorationDataModule, rows: np.ndarray, shuffle: bool) -> DataLoader:
        """Rows of the feature set, normalised with the base training rows' statistics."""
        dataset = FeatureDataset(datamodule.features, rows, datamodule.normalizers, datamodule.modalities)
        generator = torch.Generator().manual_seed(self.cfg.seed)
        return DataLoader(dataset, batch_size=self.cfg.data.batch_size, shuffle=shuffle, generator=generator)

    def _fine_tune(self, task: IncrementalTask, loader: DataLoader) -> None:
        cfg = self.cfg
        trainer = lightning.Trainer(
            max_epochs=int(cfg.task.incremental.epochs),
            accelerator=cfg.trainer.accelerator,
            devices=1,
            precision=cfg.trainer.precision,
            deterministic=cfg.trainer.deterministic,
            logger=False,
            enable_checkpointing=False,
            enable_progress_bar=False,
            enable_model_summary=False,
            limit_val_batches=0,
            log_every_n_steps=1,
        )
        trainer.fit(task.train(), train_dataloaders=loader)  # Lightning keeps the modes it is given


@torch.no_grad()
def _encode(task: IncrementalTask, loader: DataLoader) -> dict[str, np.ndarray]:
    """Each modality's encoder outputs ``[N, D_m]`` over ``loader``'s examples, in order."""
    task.eval()
    batches = [task.encode(batch) for batch in loader]
    return {m: torch.cat([b[m] for b in batches]).numpy() for m in batches[0]}


@torch.no_grad()
def _classify(task: CategorizeTask, loader: DataLoader, seen: list[int] | None = None) -> np.ndarray:
    """The top category of each example (among ``seen`` only, for a network that knows them all)."""
    task.eval()
    logits = torch.cat([task(batch) for batch in loader])
    if seen is not None:
        logits = masked(logits, category_mask(logits.shape[1], seen))
    return logits.argmax(dim=1).numpy()
