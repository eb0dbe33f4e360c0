"""Folds trained at once in forked processes: the same outputs as one after another, failures raised with
their own type, a killed piece named, and nothing left running."""

from __future__ import annotations

import os
import pickle
import signal
import time
from pathlib import Path

import pytest
import torch

from mmnet.data.problems import DatasetError, InvalidFile, Problem
from mmnet.run import train
from mmnet.tasks.parallel import run_forked
from tests.configs import compose_train
from tests.test_train_entry import SMALL_MODEL, _tiny_overrides


def _square_with_threads(x: int) -> tuple[int, int, int]:
    return x * x, torch.get_num_threads(), os.getpid()


def test_every_item_runs_in_a_process_of_its_own_with_one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        done = run_forked(_square_with_threads, [1, 2, 3], workers=2, label="items", progress=False)
    finally:
        torch.set_num_threads(before)
    assert {k: v[:2] for k, v in done.items()} == {1: (1, 1), 2: (4, 1), 3: (9, 1)}
    pids = {v[2] for v in done.values()}
    assert len(pids) == 3 and os.getpid() not in pids


def _fail_on_two(x: int) -> int:
    if x == 2:
        raise DatasetError([Problem("obj/exec_1/shake", Path("obj/audio.wav"), "a WAV file")], hint="item 2")
    time.sleep(30 if x == 1 else 0)  # still running when 2 fails: must be stopped, not waited for
    return x


def test_a_failure_is_raised_with_its_type_and_the_others_are_stopped():
    start = time.perf_counter()
    with pytest.raises(DatasetError, match=r"obj/audio.wav: invalid; expected a WAV file\nitem 2") as error:
        run_forked(_fail_on_two, [1, 2, 3], workers=2, label="items", progress=False)
    assert time.perf_counter() - start < 20
    assert error.value.problems[0].recording == "obj/exec_1/shake"


def test_bad_input_errors_pickle_whole():
    problem = Problem("obj/exec_1/shake", Path("obj/audio.wav"), "a WAV file")
    for error in (DatasetError([problem], hint="a hint"), InvalidFile(Path("obj/ttrq0.txt"), "torques")):
        copy = pickle.loads(pickle.dumps(error))
        assert type(copy) is type(error) and str(copy) == str(error) and copy.__dict__ == error.__dict__


class _Unpicklable(Exception):
    def __init__(self, a, b):
        super().__init__(f"{a} and {b}")


def _unpicklable(x: int) -> int:
    raise _Unpicklable(x, "a lambda")


def test_an_error_that_does_not_pickle_back_comes_as_its_traceback():
    with pytest.raises(RuntimeError, match=r"_Unpicklable: 0 and a lambda"):
        run_forked(_unpicklable, [0], workers=1, label="items", progress=False)


def _killed_on_one(x: int) -> int:
    if x == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    return x


def test_a_process_that_dies_without_a_result_is_named():
    with pytest.raises(RuntimeError, match=r"1: its process ended without a result \(killed by SIGKILL\)"):
        run_forked(_killed_on_one, [0, 1], workers=2, label="items", progress=False)


def test_folds_at_once_write_what_folds_one_after_another_write(tiny_root, tmp_path):
    overrides = [
        *_tiny_overrides(tiny_root, tmp_path / "cache"),
        *SMALL_MODEL,
        "behavior=hold",
        "cv.folds=[0,1]",
    ]
    apart = train(compose_train([*overrides, "threads=1", "parallel_folds=1"]), tmp_path / "apart")
    together = train(compose_train([*overrides, "parallel_folds=2"]), tmp_path / "together")
    assert together == apart
    for k in (0, 1):
        a = torch.load(tmp_path / "apart" / f"fold{k}" / "predictions.pt", weights_only=False)
        b = torch.load(tmp_path / "together" / f"fold{k}" / "predictions.pt", weights_only=False)
        torch.testing.assert_close(b["probs"], a["probs"], rtol=0, atol=0)
        assert (tmp_path / "together" / f"fold{k}" / "checkpoints" / "best.ckpt").is_file()
