"""The sorting job (``task=sort``): the sorting paper's whole loop on scenes and bottle sounds.

1. The scenes (`mmnet.data.scenes`), generated when synthetic and absent, split by scene into train /
   validation / test (``cv.test_fraction``, ``cv.val_fraction``, ``cv.seed``).
2. The ears: the contents run at ``task.contents_run``, or, without one, the default contents model
   trained first into ``<run>/contents/`` (a task=contents run composed with ``task.contents_overrides``).
3. The grounding model trained on the training scenes' expressions, the checkpoint with the best
   validation accuracy kept (``fold0/``, like every family).
4. Grounding accuracy at IoU > 0.5 of every test instruction's object part and place part.
5. Episodes of every validation and test instruction (`mmnet.tasks.sort.episodes`) with the ``vision``,
   ``all`` and ``early`` strategies; the early-stopping threshold is the lowest whose validation success
   is within ``task.stop_tolerance`` of listening to every candidate. ``fold0/episodes.jsonl`` logs the
   test episodes, ``fold0/grounding.pt`` the boxes, ``fold0/metrics.json`` the figures.
"""

from __future__ import annotations

import json
import logging
from collections import defaultdict
from pathlib import Path

import lightning
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from rich.progress import track
from sklearn.cluster import KMeans

from mmnet.data.scenes.datamodule import SceneDataModule, scene_expressions
from mmnet.data.scenes.instructions import Instruction
from mmnet.data.scenes.prepare import PreparedScenes, prepare_scenes, split_scenes
from mmnet.data.splits import Fold
from mmnet.errors import ConfigError
from mmnet.files import save_torch, write_json, write_text
from mmnet.tasks.contents.job import ContentsJob
from mmnet.tasks.folds import cross_validate, model_options
from mmnet.tasks.sort.episodes import STRATEGIES, Grounding, choose_threshold, hit, run_episode
from mmnet.tasks.sort.listen import ContentsEars
from mmnet.tasks.sort.task import GroundingTask
from mmnet.tasks.trainer import fit_and_select

log = logging.getLogger(__name__)

CONF_DIR = Path(__file__).resolve().parents[3] / "conf"
"""The Hydra config root the default contents run is composed from."""


def data_summary(data: PreparedScenes) -> dict:
    """Scenes, instructions, and how many need sound, in all and per template."""
    per_template: dict[int, int] = defaultdict(int)
    for ins in data.instructions:
        per_template[ins.template] += 1
    sound = sum(ins.sound for ins in data.instructions)
    n = len(data.instructions)
    return {
        "scenes": len(data.scenes),
        "instructions": n,
        "per_scene": n / max(len(data.scenes), 1),
        "vision_only": n - sound,
        "vision_only_share": (n - sound) / max(n, 1),
        "sound": sound,
        "per_template": dict(sorted(per_template.items())),
        "skipped": [p.as_dict() for p in data.skipped],
    }


def compose_contents(overrides: list[str]) -> DictConfig:
    """The train config with ``overrides`` (from inside a Hydra app, or from plain Python)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        return compose(config_name="train", overrides=overrides)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="train", overrides=overrides)


def train_default_contents(cfg: DictConfig, run_dir: Path) -> Path:
    """Train (or finish) the default contents run in ``run_dir`` and return it."""
    overrides = [*cfg.task.contents_overrides, f"cache_dir={cfg.cache_dir}", f"progress={cfg.progress}"]
    overrides += [f"workers={cfg.workers}", f"seed={cfg.seed}"]
    contents_cfg = compose_contents(overrides)
    if contents_cfg.task.name != "contents":
        raise ConfigError(f"task.contents_overrides must compose a task=contents run, got {overrides}")
    (run_dir / ".hydra").mkdir(parents=True, exist_ok=True)
    write_text(run_dir / ".hydra" / "config.yaml", OmegaConf.to_yaml(contents_cfg))
    log.info("no task.contents_run: training the default contents model first, into %s", run_dir)
    print(f"task.contents_run is not set: training the default contents model first ({run_dir})")
    cross_validate(ContentsJob(contents_cfg), run_dir)
    return run_dir


def fit_anchors(shapes: np.ndarray, n: int, seed: int) -> list[list[float]]:
    """``n`` anchor shapes: k-means of the training boxes' widths and heights (YOLO's choice of anchors),
    sorted by area."""
    centres = KMeans(n, n_init=10, random_state=seed).fit(shapes).cluster_centers_
    return sorted(centres.round(2).tolist(), key=lambda wh: wh[0] * wh[1])


class SortJob:
    """One split of the scenes (`mmnet.tasks.folds.FamilyJob`)."""

    name = "sort"

    def __init__(self, cfg: DictConfig) -> None:
        if cfg.cv.kind != "random":
            raise ConfigError(
                f"task=sort splits the scenes at random (cv=scenes), not cv.kind={cfg.cv.kind!r}"
            )
        self.cfg = cfg
        self.data: PreparedScenes | None = None
        self.ears: ContentsEars | None = None
        self.fold: Fold | None = None

    def prepare(self, run_dir: Path) -> list[int]:
        cfg = self.cfg
        self.data = data = prepare_scenes(cfg)
        contents_run = cfg.task.contents_run
        if contents_run is None:
            contents_run = train_default_contents(cfg, run_dir / "contents")
        self.ears = ContentsEars(contents_run)
        if not self.ears.knows_fill and any(i.template == 4 for i in data.instructions):
            raise ConfigError(
                f"task.contents_run={contents_run} was trained with target={self.ears.target}: the <weight> "
                "instructions (template 4) need a target=content_fill run"
            )
        self.fold = split_scenes(data, cfg.cv.test_fraction, cfg.cv.val_fraction, cfg.cv.seed)
        for split, rows in (("val", self.fold.val), ("test", self.fold.test)):
            self.ears.check_scenes([data.scenes[r] for r in rows], data.root, split)
        summary = data_summary(data)
        write_json(run_dir / "data.json", summary)
        log.info(
            "%d scenes, %d instructions (%.1f per scene), %.1f%% resolvable by vision alone",
            summary["scenes"],
            summary["instructions"],
            summary["per_scene"],
            100 * summary["vision_only_share"],
        )
        return [0]

    def run_fold(self, index: int, fold_dir: Path) -> dict | None:
        cfg, data = self.cfg, self.data
        seed, fold = cfg.cv.seed + index, self.fold
        lightning.seed_everything(seed, workers=True, verbose=False)
        datamodule = SceneDataModule(
            data,
            fold,
            per_scene=cfg.data.expressions_per_scene,
            augment=cfg.data.augment,
            batch_size=cfg.data.batch_size,
            num_workers=cfg.data.num_workers,
            pin_memory=cfg.data.pin_memory,
            seed=seed,
        )
        model = model_options(cfg)
        model["anchors"] = fit_anchors(datamodule.training_boxes(), cfg.model.anchors, seed)
        task = GroundingTask(datamodule.spec, model, cfg.optim.lr, cfg.optim.weight_decay)
        _, task = fit_and_select(cfg, task, datamodule, fold_dir)
        if task is None:
            return None
        grounded = {split: ground(task.cpu().eval(), datamodule, split) for split in ("val", "test")}
        save_torch(fold_dir / "grounding.pt", grounded)
        metrics = {"fold": index, **split_sizes(data, fold)}
        test_scenes = {data.scenes[r].id for r in fold.test}
        per_template = defaultdict(int)
        for ins in data.instructions:
            per_template[str(ins.template)] += ins.scene in test_scenes
        metrics["test_per_template"] = dict(sorted(per_template.items()))
        metrics["grounding"] = grounding_metrics(data, fold.test, grounded["test"])
        metrics["episodes"], logs = self.episodes(fold, grounded, seed)
        write_text(fold_dir / "episodes.jsonl", "".join(_json_line(e) for e in logs))
        return metrics

    def episodes(self, fold: Fold, grounded: dict, seed: int) -> tuple[dict, list[dict]]:
        """Validation episodes choose the threshold; test episodes with every strategy are reported."""
        cfg, data = self.cfg, self.data
        val = Episodes(data, fold.val, grounded["val"], self.ears, "val", seed, cfg.progress)
        manipulate_all = val.success("all")
        threshold = choose_threshold(
            lambda t: (val.success("early", t), val.manipulations("early", t)),
            manipulate_all,
            cfg.task.stop_tolerance,
        )
        test = Episodes(data, fold.test, grounded["test"], self.ears, "test", seed, cfg.progress)
        logs = [e.as_dict() for s in STRATEGIES for e in test.run(s, threshold)]
        out = {
            "threshold": threshold,
            "val_success_all": manipulate_all,
            "val_success_early": val.success("early", threshold),
        }
        for strategy in STRATEGIES:
            out[strategy] = test.summary(strategy, threshold)
        return out, logs

    def results(self, per_fold: list[dict]) -> dict:
        cfg = self.cfg
        return {
            "model": cfg.model.name,
            "data": cfg.data.name,
            "data_root": str(Path(self.data.root).resolve()),
            "contents_run": str(self.ears.run_dir) if self.ears else None,
            "folds": per_fold,
            **per_fold[0],
        }

    def describe(self, results: dict) -> str:
        g, e = results["grounding"], results["episodes"]
        vision, both, early = (e[s] for s in ("vision", "all", "early"))
        return (
            f"sorting: visual expressions grounded {100 * g['object_vision']:.1f}%, sound expressions "
            f"{100 * g['object_sound']:.1f}% by vision; success vision-only {100 * vision['success']:.1f}%, "
            f"audio-visual {100 * both['success']:.1f}% ({both['manipulations']:.2f} manipulations), "
            f"early stop {100 * early['success']:.1f}% ({early['manipulations']:.2f})"
        )


def _json_line(record: dict) -> str:
    return json.dumps(record) + "\n"


def split_sizes(data: PreparedScenes, fold: Fold) -> dict:
    """Scenes and instructions of each split."""
    splits = (("train", fold.train), ("val", fold.val), ("test", fold.test))
    ids = {name: {data.scenes[r].id for r in rows} for name, rows in splits}
    counts = {f"{name}_scenes": len(s) for name, s in ids.items()}
    for name, scenes in ids.items():
        counts[f"{name}_instructions"] = sum(i.scene in scenes for i in data.instructions)
    return counts


@torch.no_grad()
def ground(task: GroundingTask, datamodule: SceneDataModule, split: str) -> dict:
    """Every expression of the split's scenes grounded: expression index -> best box, probability and
    candidates, in image pixels."""
    out = {}
    data = datamodule.data
    for batch in datamodule.loader(split, shuffle=False):
        result = task.ground(batch)
        rows = [datamodule.expressions[int(j)].scene for j in batch["expression"]]
        for e, (j, row) in enumerate(zip(batch["expression"].tolist(), rows, strict=True)):
            scale = torch.tensor(np.tile(data.scales[row], 2))
            boxes, probs = result["candidates"][e]
            out[j] = {
                "box": (result["box"][e] * scale).tolist(),
                "score": float(result["score"][e]),
                "candidates": [((b * scale).tolist(), float(p)) for b, p in zip(boxes, probs, strict=True)],
            }
    return out


def _expression_index(data: PreparedScenes, expressions) -> dict[tuple[str, str, str], int]:
    return {(data.scenes[e.scene].id, e.role, e.text): j for j, e in enumerate(expressions)}


def grounding_metrics(data: PreparedScenes, rows: np.ndarray, grounded: dict) -> dict:
    """Accuracy at IoU > 0.5 of the test instructions' object and place parts against the truth: overall,
    for visual and for sound expressions, per template; and how often a sound expression's one box is a
    bottle (what vision can do for it)."""
    index = _expression_index(data, scene_expressions(data))
    scenes = {data.scenes[r].id: data.scenes[r] for r in rows}
    hits: dict[str, list[bool]] = defaultdict(list)
    for ins in data.instructions:
        if ins.scene not in scenes:
            continue
        obj = grounded[index[(ins.scene, "object", ins.object_part)]]["box"]
        place = grounded[index[(ins.scene, "place", ins.place_part)]]["box"]
        object_hit, place_hit = hit(tuple(obj), ins.target_box), hit(tuple(place), ins.place_box)
        kind = "sound" if ins.sound else "vision"
        hits["object"].append(object_hit)
        hits[f"object_{kind}"].append(object_hit)
        hits["place"].append(place_hit)
        hits[f"place_{kind}"].append(place_hit)
        hits[f"object_t{ins.template}"].append(object_hit)
        hits[f"place_t{ins.template}"].append(place_hit)
        if ins.sound:
            bottles = [b.box for b in scenes[ins.scene].of_kind("bottle")]
            hits["sound_found_a_bottle"].append(any(hit(tuple(obj), b) for b in bottles))
            hits["sound_chance"].append(1.0 / max(len(bottles), 1))
    return {k: float(np.mean(v)) for k, v in sorted(hits.items())} | {"instructions": len(hits["object"])}


class Episodes:
    """The episodes of one split's instructions, every bottle heard once per instruction (the same
    recording whatever the strategy, so strategies compare on the same sounds)."""

    def __init__(
        self,
        data: PreparedScenes,
        rows: np.ndarray,
        grounded: dict,
        ears: ContentsEars,
        split: str,
        seed: int,
        progress: bool,
    ) -> None:
        index = _expression_index(data, scene_expressions(data))
        self.scenes = {data.scenes[r].id: data.scenes[r] for r in rows}
        self.instructions: list[tuple[int, Instruction]] = [
            (i, ins) for i, ins in enumerate(data.instructions) if ins.scene in self.scenes
        ]
        self.groundings = {}
        for i, ins in self.instructions:
            obj = grounded[index[(ins.scene, "object", ins.object_part)]]
            place = grounded[index[(ins.scene, "place", ins.place_part)]]
            candidates = obj["candidates"] if ins.sound else [(obj["box"], obj["score"])]
            self.groundings[i] = Grounding(tuple(place["box"]), tuple((tuple(b), p) for b, p in candidates))
        self.heard: dict[tuple[int, int], dict] = {}
        self.ears, self.split, self.seed = ears, split, seed
        self.progress = progress
        self._cache: dict[tuple[str, float], list] = {}

    def _listen(self, instruction: int):
        def listen(bottle):
            key = (instruction, bottle.id)
            if key not in self.heard:
                rng = np.random.default_rng((self.seed, instruction, bottle.id))
                self.heard[key] = self.ears.listen(bottle, self.split, rng)
            return self.heard[key]

        return listen

    def run(self, strategy: str, threshold: float = 1.0) -> list:
        key = (strategy, threshold if strategy == "early" else 1.0)
        if key not in self._cache:
            described = f"{self.split} episodes ({strategy})"
            self._cache[key] = [
                run_episode(
                    i, ins, self.scenes[ins.scene], self.groundings[i], self._listen(i), strategy, threshold
                )
                for i, ins in track(self.instructions, description=described, disable=not self.progress)
            ]
        return self._cache[key]

    def success(self, strategy: str, threshold: float = 1.0) -> float:
        episodes = [e for e in self.run(strategy, threshold) if e.sound]
        return float(np.mean([e.success for e in episodes])) if episodes else float("nan")

    def manipulations(self, strategy: str, threshold: float = 1.0) -> float:
        episodes = [e for e in self.run(strategy, threshold) if e.sound]
        return float(np.mean([e.manipulations for e in episodes])) if episodes else float("nan")

    def summary(self, strategy: str, threshold: float) -> dict:
        """Success overall, for visual and sound instructions and per template; manipulations per episode."""
        episodes = self.run(strategy, threshold)
        groups: dict[str, list] = defaultdict(list)
        for e in episodes:
            groups["all"].append(e)
            groups["sound" if e.sound else "vision"].append(e)
            groups[f"t{e.template}"].append(e)
        out = {"success": float(np.mean([e.success for e in episodes])) if episodes else float("nan")}
        for name, group in sorted(groups.items()):
            out[f"success_{name}"] = float(np.mean([e.success for e in group]))
        sound = groups.get("sound", [])
        out["manipulations"] = float(np.mean([e.manipulations for e in sound])) if sound else 0.0
        heard = [h["recognised"] for e in sound for h in e.heard if h["recognised"] is not None]
        if heard:  # how often listening alone names a heard bottle's content (and fill) right
            out["recognition"] = float(np.mean(heard))
        out["episodes"] = len(episodes)
        return out
