"""The robot's ears in a sorting episode: a trained contents run (``task=contents``) and the bottle clips
it held out.

When the robot picks up a bottle and performs yaw, roll, pitch and shake, what it hears is drawn from the
contents run's own held-out recordings of that bottle's true content and fill: its test split for test
scenes, its validation split for the validation scenes that choose the early-stopping threshold (so no
test recording helps choose anything). Each draw is one example of the run's protocol (for ``action=all``
one random segment of each of the four actions of the bottle, concatenated; for one action, a segment of
it), classified by the run's best checkpoint.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from mmnet.data.bottles.datamodule import (
    BottleDataModule,
    BottleExamples,
    collate,
    examples_for,
    target_classes,
)
from mmnet.data.bottles.prepare import prepare_bottles
from mmnet.data.medicines import EMPTY
from mmnet.data.problems import DatasetError, Problem
from mmnet.data.scenes.scene import Scene, SceneObject
from mmnet.report.runs import run_data_config
from mmnet.tasks.contents.job import FEATURES, split_rows
from mmnet.tasks.contents.task import ContentsTask
from mmnet.tasks.sort.episodes import Posterior


def check_contents_run(run_dir: Path) -> None:
    """Raises a DatasetError naming ``run_dir`` and what it lacks when it is not a finished contents run."""
    results = run_dir / "results.json"
    checkpoint = run_dir / "fold0" / "checkpoints" / "best.ckpt"
    task = json.loads(results.read_text()).get("task") if results.is_file() else None
    if task != "contents" or not checkpoint.is_file():
        found = f"a task={task} run" if task else "no results.json"
        if task == "contents":
            found = f"no model at {checkpoint.relative_to(run_dir)}"
        expected = (
            f"a finished task=contents run (results.json and fold0/checkpoints/best.ckpt); found {found}"
        )
        raise DatasetError(
            [Problem(str(run_dir), run_dir, expected)],
            hint="Point task.contents_run at a `python train.py task=contents` run, or null to train one.",
        )


class ContentsEars:
    """Posteriors of the contents run at ``run_dir`` on held-out recordings of a bottle.

    Raises:
        DatasetError: when ``run_dir`` is not a finished contents run.
    """

    def __init__(self, run_dir: Path | str) -> None:
        self.run_dir = Path(run_dir)
        check_contents_run(self.run_dir)
        cfg = run_data_config(self.run_dir)
        self.target = cfg.target
        self.classes = [c if isinstance(c, tuple) else (c, None) for c in target_classes(cfg.target)]
        self.task = ContentsTask.load_from_checkpoint(
            self.run_dir / "fold0" / "checkpoints" / "best.ckpt", map_location="cpu"
        ).eval()
        data = prepare_bottles(cfg)
        seed = cfg.cv.seed
        rows = split_rows(data, cfg.target, seed)
        features = FEATURES[cfg.model.kind]
        module = BottleDataModule(data, rows, cfg.action.name, cfg.target, features, seed=seed)
        self.examples: dict[str, dict[tuple, list]] = {}
        for split in ("val", "test"):
            by_bottle = defaultdict(list)
            for example in examples_for(data, rows[split], cfg.action.name, features, seed):
                by_bottle[_bottle_key(*example.bottle)].append(example)
            self.examples[split] = dict(by_bottle)
        self.frames, self.patches, self.scaler = module.frames, features == "log_mel", module.scaler

    @property
    def knows_fill(self) -> bool:
        """Whether the run tells fill levels apart (``target=content_fill``)."""
        return self.target == "content_fill"

    def check_scenes(self, scenes: list[Scene], root: Path, split: str) -> None:
        """Raises a DatasetError naming every scene json with a bottle the run holds no recording of."""
        problems = []
        for scene in scenes:
            for bottle in scene.of_kind("bottle"):
                if _bottle_key(bottle.content, bottle.fill) not in self.examples[split]:
                    problems.append(
                        Problem(
                            scene.id,
                            root / "scenes" / f"{scene.id}.json",
                            f"bottles whose content and fill the contents run {self.run_dir} knows and holds "
                            f"{split} recordings of; object {bottle.id} holds {bottle.content} {bottle.fill}",
                        )
                    )
        if problems:
            raise DatasetError(
                problems, hint="Train the contents run on bottle data with every content and fill."
            )

    @torch.no_grad()
    def listen(self, bottle: SceneObject, split: str, rng: np.random.Generator) -> Posterior:
        """The run's posterior ``(content, fill) -> probability`` on one recording of ``bottle`` drawn
        from the ``split`` clips (fill None for a content-only run)."""
        pool = self.examples[split][_bottle_key(bottle.content, bottle.fill)]
        example = pool[int(rng.integers(len(pool)))]
        dataset = BottleExamples(
            self.frames, [example], np.zeros(1, dtype=np.int64), self.patches, self.scaler
        )
        probs = self.task(collate([dataset[0]])).softmax(-1)[0].tolist()
        return {c: p for c, p in zip(self.classes, probs, strict=True)}


def _bottle_key(content: str, fill: str) -> tuple[str, str]:
    return (content, "0" if content == EMPTY else fill)
