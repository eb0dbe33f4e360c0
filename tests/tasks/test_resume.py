"""A killed run, rerun with the same command, writes exactly what an uninterrupted run writes.

Each run is a separate process (as a user's would be; forked from a server that has imported mmnet,
`tests.processes`), killed with SIGKILL at one point: in the middle of a training epoch, between two
epochs, between the first epoch's ``best.ckpt`` and its ``last.ckpt`` (a fresh restart beside a stale
best), while testing the selected checkpoint, between two folds. Its folds train at once in forked
processes (``parallel_folds=2``), which die with it. The rerun must then give
``results.json``, every ``metrics.json`` and every ``predictions.pt`` identical to an uninterrupted
run's: same batches, same dropout draws, same checkpoint selection.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import torch

from tests.processes import call_in_fresh_process
from tests.test_train_entry import SMALL_MODEL, _tiny_overrides

REPO = Path(__file__).resolve().parents[2]


def _killing_run(point: str, run_dir: str, overrides: list[str]) -> None:
    """``train`` with a ``SIGKILL`` of the whole run at ``point`` ("none": never), in a process of its own."""
    import signal

    import lightning

    import mmnet.tasks.categorize.job as job
    import mmnet.tasks.trainer as trainer_module
    from mmnet.run import train
    from tests.configs import compose_train

    run_pid = os.getpid()

    def kill():  # the whole run, as a user's kill would: folds training at once in forked processes die too
        os.kill(run_pid, signal.SIGKILL)
        os.kill(os.getpid(), signal.SIGKILL)

    class Kill(lightning.Callback):
        def on_train_batch_start(self, trainer, module, batch, batch_idx):
            if point == "mid-epoch" and trainer.current_epoch == 1 and batch_idx == 1:
                kill()

        def on_train_epoch_start(self, trainer, module):
            if point == "between-epochs" and trainer.current_epoch == 2:
                kill()

    make_trainer = trainer_module.make_trainer

    def killing_trainer(*args, **kwargs):
        trainer = make_trainer(*args, **kwargs)
        trainer.callbacks.insert(0, Kill())
        return trainer

    predict, run_fold = job._predict, job.CategorizeJob.run_fold

    def killing_predict(task, datamodule, fractions, split="test"):
        if point == "testing" and split == "test" and datamodule.fold.index == 1:
            kill()
        return predict(task, datamodule, fractions, split)

    def killing_run_fold(self, index, fold_dir):
        if point == "between-folds" and index == 1:
            kill()
        return run_fold(self, index, fold_dir)

    save_checkpoint = trainer_module.AtomicCheckpointIO.save_checkpoint

    def killing_save(self, checkpoint, path, storage_options=None):
        if point == "between-checkpoints" and str(path).endswith("last.ckpt") and checkpoint["epoch"] == 0:
            kill()  # best.ckpt of the first epoch is written, last.ckpt is not
        return save_checkpoint(self, checkpoint, path, storage_options)

    trainer_module.make_trainer = killing_trainer
    job._predict, job.CategorizeJob.run_fold = killing_predict, killing_run_fold
    trainer_module.AtomicCheckpointIO.save_checkpoint = killing_save
    train(compose_train(overrides), run_dir)


POINTS = ("mid-epoch", "between-epochs", "between-checkpoints", "testing", "between-folds")


def _run(point: str, run_dir: Path, overrides: list[str]) -> int:
    env = os.environ | {"OMP_NUM_THREADS": "1"}
    done = call_in_fresh_process(_killing_run, point, str(run_dir), overrides, cwd=REPO, env=env)
    assert done.returncode in (0, -9), done.stderr[-3000:]
    return done.returncode


def _outputs(run_dir: Path) -> dict:
    out = {"results.json": json.loads((run_dir / "results.json").read_text())}
    for fold in sorted(run_dir.glob("fold*")):
        out[f"{fold.name}/metrics.json"] = json.loads((fold / "metrics.json").read_text())
        out[f"{fold.name}/predictions.pt"] = torch.load(fold / "predictions.pt", weights_only=True)
    return out


def _same(a, b) -> bool:
    if torch.is_tensor(a):
        return torch.is_tensor(b) and a.shape == b.shape and torch.equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


@pytest.fixture(scope="module")
def setup(tiny_root, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("resume")
    overrides = [
        *_tiny_overrides(tiny_root, tmp / "cache"),
        *SMALL_MODEL,
        "trainer.max_epochs=3",
        "model.audio.dropout=0.5",  # dropout draws: a resumed fit must restore the random state too
        "model.haptic.dropout=0.5",
        "behavior=hold",
        "cv.folds=[0,1]",
        "parallel_folds=2",  # at once even beside another test worker, which the default would wait for
    ]
    assert _run("none", tmp / "uninterrupted", overrides) == 0
    return tmp, overrides, _outputs(tmp / "uninterrupted")


@pytest.mark.parametrize("point", POINTS)
def test_a_killed_run_resumes_to_the_same_outputs(setup, point):
    tmp, overrides, reference = setup
    run_dir = tmp / point
    assert _run(point, run_dir, overrides) == -9, "the run was not killed where the test meant to kill it"
    assert not (run_dir / "results.json").exists()
    assert _run("none", run_dir, overrides) == 0
    resumed = _outputs(run_dir)
    assert resumed.keys() == reference.keys()
    different = [name for name in reference if not _same(resumed[name], reference[name])]
    assert not different, f"resumed after a kill {point}, these differ from an uninterrupted run: {different}"


def test_last_checkpoint_is_the_last_epoch_even_when_validation_stops_improving(tiny_root, tmp_path):
    from mmnet.run import train
    from tests.configs import compose_train

    overrides = [
        *_tiny_overrides(tiny_root, tmp_path / "cache"),
        "model=haptic",
        "behavior=hold",
        "cv.folds=[0]",
        "trainer.max_epochs=3",
        "optim.lr=0.0",  # the model never changes: validation never improves after the first epoch
    ]
    train(compose_train(overrides), tmp_path / "run")
    checkpoints = tmp_path / "run" / "fold0" / "checkpoints"
    last = torch.load(checkpoints / "last.ckpt", weights_only=False)
    best = torch.load(checkpoints / "best.ckpt", weights_only=False)
    assert last["global_step"] == 3 * 2  # three epochs of 2 steps (9 training rows, batches of 5)
    assert last["epoch"] == 2  # saved at the end of the third epoch (0-based)
    assert best["global_step"] == 2  # the first epoch's, never bettered
