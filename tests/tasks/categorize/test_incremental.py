"""Class-incremental categorization: the masked head, distillation that vanishes for a teacher equal to the
student, nearest class mean that adds a category without touching the old ones, a rehearsal memory
that keeps its bound, and the whole job on the tiny data."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from mmnet.evaluate import evaluate
from mmnet.run import train
from mmnet.tasks.categorize.incremental import (
    EMBEDDINGS,
    MASKED,
    METHODS,
    ExemplarMemory,
    IncrementalTask,
    NearestClassMean,
    choose_embedding,
    fused_embedding,
    herding,
    split_categories,
)
from mmnet.tasks.categorize.schedules import fusion_model
from tests.configs import compose_train
from tests.models.test_classifier import ALL, SPEC, _batch, _cfg
from tests.test_train_entry import SMALL_MODEL, _tiny_overrides


def _unit(rng, n, d=8):
    x = rng.normal(size=(n, d))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def test_the_head_masks_unseen_categories_and_distilling_an_equal_teacher_adds_nothing():
    torch.manual_seed(0)
    task = IncrementalTask(SPEC, fusion_model(_cfg(ALL), "joint"), lr=1e-3, seen=[0, 2])
    task.eval()
    batch = _batch()
    logits = task(batch)
    assert (logits[:, 1] == MASKED).all() and (logits[:, [0, 2]] > MASKED).all()
    task.see(1)
    assert (task(batch)[:, 1] > MASKED).all()
    alone, *_ = task.evaluate(batch, "train")
    task.teach(task.clone())
    distilled, *_ = task.evaluate(batch, "train")
    torch.testing.assert_close(distilled, alone)
    other = task.clone()
    with torch.no_grad():
        other.model.fusion.fuse.weight.mul_(-1.0)  # a teacher that disagrees
    task.teach(other)
    assert task.evaluate(batch, "train")[0] > alone + 1e-3
    task.teach(None)
    twin = task.clone()
    assert twin.seen.tolist() == [True, True, True] and twin.hparams.seen == [0, 2]  # the buffer is the truth
    torch.testing.assert_close(twin(batch), task(batch))


def test_nearest_class_mean_adds_a_category_without_changing_the_old_ones():
    rng = np.random.default_rng(0)
    ncm = NearestClassMean()
    for c in range(4):
        ncm.add(c, _unit(rng, 10) + 0.5 * np.eye(8)[c])
    queries = _unit(rng, 200)
    before, means = ncm.predict(queries), {c: m.copy() for c, m in ncm.means.items()}
    ncm.add(4, _unit(rng, 10) + 0.5 * np.eye(8)[4])
    after = ncm.predict(queries)
    assert all(np.array_equal(ncm.means[c], m) for c, m in means.items())
    moved = after != before
    assert (after[moved] == 4).all() and moved.any() and not moved.all()


def test_the_fused_embedding_normalises_each_modality_then_the_whole():
    rng = np.random.default_rng(2)
    parts = {"vision": rng.normal(size=(5, 3)) * 100.0, "audio": rng.normal(size=(5, 4))}
    fused = fused_embedding(parts)
    assert fused.shape == (5, 7)
    np.testing.assert_allclose(np.linalg.norm(fused, axis=1), 1.0)
    np.testing.assert_allclose(np.linalg.norm(fused[:, :3], axis=1), np.sqrt(0.5))  # equal shares
    centres = {"vision": parts["vision"][0], "audio": np.zeros(4)}
    np.testing.assert_allclose(fused_embedding(parts, centres)[1:, 3:], fused[1:, 3:])
    assert np.allclose(fused_embedding(parts, centres)[0, :3], 0.0)


def test_the_embedding_is_chosen_on_validation_and_centring_tells_apart_categories_on_one_ray():
    rng = np.random.default_rng(3)
    ray = np.ones(6) / np.sqrt(6)  # two categories whose outputs differ only in strength along one ray

    def draw(c, n):
        return {"haptic": (10.0 + 10.0 * c) * ray + rng.normal(size=(n, 6))}

    train = {c: draw(c, 30) for c in range(2)}
    chosen, centres, accuracy = choose_embedding(train, {c: draw(c, 30) for c in range(2)})
    assert chosen == "centred" and accuracy["centred"] > 0.95 and accuracy["normalised"] < 0.8
    everything = np.concatenate([t["haptic"] for t in train.values()])
    np.testing.assert_allclose(centres["haptic"], everything.mean(axis=0))
    clean = {c: {"haptic": np.eye(6)[c] + 0.1 * rng.normal(size=(10, 6))} for c in range(4)}
    chosen, centres, accuracy = choose_embedding(clean, clean)
    assert (
        chosen == "normalised" and centres is None and accuracy["normalised"] == 1.0
    )  # a tie keeps the first


def test_the_rehearsal_memory_never_exceeds_its_bound():
    rng = np.random.default_rng(1)
    memory = ExemplarMemory(10)
    offset = 0
    for c in range(7):
        rows = np.arange(offset, offset + 6)
        offset += 6
        memory.add(c, rows, _unit(rng, 6))
        kept = memory.rows()
        assert len(kept) <= 10 and len(np.unique(kept)) == len(kept)
        assert all(len(r) <= 10 // (c + 1) for r in memory.by_category.values())
    embeddings = _unit(rng, 9)
    picked = herding(embeddings, 4)
    assert len(set(picked)) == 4
    assert picked[0] == np.argmin(np.linalg.norm(embeddings - embeddings.mean(0), axis=1))
    with pytest.raises(ValueError, match="memory capacity"):
        ExemplarMemory(-1)


def test_the_categories_split_is_a_seeded_draw():
    base, added = split_categories(20, 15, seed=0)
    assert len(base) == 15 and len(added) == 5 and sorted(base + added) == list(range(20))
    assert split_categories(20, 15, seed=0) == (base, added) != split_categories(20, 15, seed=1)
    with pytest.raises(ValueError, match="task.incremental.base must be in 1..19"):
        split_categories(20, 20, seed=0)


def test_the_job_reports_every_method_after_each_addition(tiny_root, tmp_path):
    overrides = [
        *_tiny_overrides(tiny_root, tmp_path / "cache"),
        *SMALL_MODEL,
        "task=incremental",
        "behavior=hold",
        "cv.folds=[0]",
        "task.incremental.base=2",
        "task.incremental.memory=4",
        "task.incremental.epochs=1",
    ]
    results = train(compose_train(overrides), tmp_path / "run")
    assert results["task"] == "incremental" and len(results["base"]) == 2 and len(results["added"]) == 1
    fold = json.loads((tmp_path / "run" / "fold0" / "incremental.json").read_text())
    for m in METHODS:
        steps = fold["steps"][m]
        assert [s["categories"] for s in steps] == [2, 3]
        assert steps[0]["new"] is None and steps[1]["new"] is not None
        assert all(0 <= s["overall"] <= 1 for s in steps)
    assert fold["ncm_embedding"]["name"] in EMBEDDINGS
    assert set(fold["ncm_embedding"]["val_accuracy"]) == set(EMBEDDINGS)
    assert (tmp_path / "run" / "fold0" / "base" / "checkpoints" / "best.ckpt").is_file()
    assert (tmp_path / "run" / "fold0" / "joint" / "checkpoints" / "best.ckpt").is_file()
    assert results["best_incremental"] in ("naive", "ncm", "icarl")
    written = evaluate(OmegaConf.create({"run_dir": str(tmp_path / "run")}))
    assert {"incremental.md", "incremental.csv", "incremental_hold_fusion.png"} <= set(written)
    table = (tmp_path / "run" / "report" / "incremental.md").read_text()
    assert "naive fine-tuning: old / new / all" in table and "points below joint training" in table
    assert "chosen on the base categories' validation objects: fold 0: " in table
