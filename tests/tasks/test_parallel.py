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

import mmnet.tasks.parallel
from mmnet.data.problems import DatasetError, InvalidFile, Problem
from mmnet.run import train
from mmnet.tasks.parallel import OtherTasks, quickest_workers, run_forked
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


def _sleep_and_time(x: int) -> tuple[float, float]:
    start = time.monotonic()
    time.sleep(1.0)
    return start, time.monotonic()


class _Busy:
    """Another job's two runnable tasks until ``calls`` counts have been made, then none: the count
    `OtherTasks` gives, which includes this run's running pieces."""

    def __init__(self, calls: int, running: list) -> None:
        self.calls, self.seen, self.running = calls, 0, running

    def __call__(self) -> float:
        self.seen += 1
        return (2.0 if self.seen <= self.calls else 0.0) + len(self.running)


def _overlapping(spans: dict) -> bool:
    (a_start, a_end), (b_start, b_end) = sorted(spans.values())
    return b_start < a_end


def test_on_a_busy_machine_pieces_wait_for_the_other_job(monkeypatch):
    monkeypatch.setattr(mmnet.tasks.parallel, "RECHECK_S", 0.2)
    one = [None]  # the one piece running whenever the count is taken
    busy = run_forked(_sleep_and_time, [1, 2], 2, "items", False, other_tasks=_Busy(99, one))
    assert not _overlapping(busy)  # one at a time: the second started after the first had finished
    idle = run_forked(_sleep_and_time, [1, 2], 2, "items", False, other_tasks=_Busy(0, one))
    assert _overlapping(idle)
    # the other job ending while the first piece runs lets the second start beside it
    later = _Busy(1, one)
    freed = run_forked(_sleep_and_time, [1, 2], 2, "items", False, other_tasks=later)
    assert _overlapping(freed) and later.seen == 2


def test_other_tasks_are_the_runnable_count_of_proc_loadavg_less_the_reader(tmp_path):
    loadavg = tmp_path / "loadavg"
    loadavg.write_text("2.10 1.50 0.90 3/612 4242\n")
    assert OtherTasks(samples=3, interval_s=0.0, loadavg=str(loadavg))() == 2.0
    loadavg.write_text("0.00 0.00 0.00 1/612 4242\n")
    assert OtherTasks(samples=1, loadavg=str(loadavg))() == 0.0
    assert OtherTasks(loadavg=str(tmp_path / "missing"))() == 0.0  # elsewhere nothing waits
    assert OtherTasks(samples=2, interval_s=0.05)() >= 0.0  # this machine's


def test_five_folds_on_two_cores_train_three_then_two():
    assert quickest_workers(5, 2) == 3  # 1.5 + 1 fold-times, against 3 for two, two and one
    assert quickest_workers(10, 2) == 2  # five rounds of two; three at once would take 5.5
    assert quickest_workers(2, 2) == 2 and quickest_workers(1, 2) == 1
    assert quickest_workers(5, 1) == 1  # one core: nothing gained by two processes
    assert quickest_workers(5, 8) == 5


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
