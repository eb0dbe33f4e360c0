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
from mmnet.tasks.parallel import IdleCores, run_forked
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
    """A machine with no idle core until ``calls`` checks have been made, then two."""

    def __init__(self, calls: int) -> None:
        self.calls, self.seen = calls, 0

    def __call__(self) -> float:
        self.seen += 1
        return 0.0 if self.seen <= self.calls else 2.0


def _overlapping(spans: dict) -> bool:
    (a_start, a_end), (b_start, b_end) = sorted(spans.values())
    return b_start < a_end


def test_on_a_busy_machine_pieces_wait_for_an_idle_core(monkeypatch):
    monkeypatch.setattr(mmnet.tasks.parallel, "RECHECK_S", 0.2)
    busy = run_forked(_sleep_and_time, [1, 2], workers=2, label="items", progress=False, idle_cores=_Busy(99))
    assert not _overlapping(busy)  # one at a time: the second started after the first had finished
    idle = run_forked(_sleep_and_time, [1, 2], workers=2, label="items", progress=False, idle_cores=_Busy(0))
    assert _overlapping(idle)
    # a core that becomes idle while the first piece runs lets the second start beside it
    later = _Busy(1)
    freed = run_forked(_sleep_and_time, [1, 2], workers=2, label="items", progress=False, idle_cores=later)
    assert _overlapping(freed) and later.seen == 2


def test_idle_cores_are_read_from_proc_stat(tmp_path):
    stat = tmp_path / "stat"
    stat.write_text("cpu  30 0 10 60 0 0 0 0 0 0\ncpu0 10 0 5 35 0 0 0 0 0 0\ncpu1 20 0 5 25 0 0 0 0 0 0\n")
    idle = IdleCores(first_interval_s=0.0, stat=str(stat))
    idle.cores = [0, 1]
    assert idle() == 0.0  # nothing changed between the two reads
    # cpu0 100 ticks all idle, cpu1 100 ticks 25 idle + 25 iowait: 1.5 cores idle
    stat.write_text("cpu  0\ncpu0 10 0 5 135 0 0 0 0 0 0\ncpu1 70 0 5 50 25 0 0 0 0 0\n")
    assert idle() == pytest.approx(1.5)
    idle.cores = [1]  # only the cores this process may run on count
    stat.write_text("cpu  0\ncpu0 10 0 5 235 0 0 0 0 0 0\ncpu1 170 0 5 50 25 0 0 0 0 0\n")
    idle.previous = idle._read()
    stat.write_text("cpu  0\ncpu0 10 0 5 335 0 0 0 0 0 0\ncpu1 270 0 5 50 25 0 0 0 0 0\n")
    assert idle() == 0.0
    missing = IdleCores(stat=str(tmp_path / "missing"))
    assert missing() >= 1  # elsewhere nothing waits
    idle.cores = [7]  # a file without this process's cores: nothing waits either
    assert idle() == 1


def test_idle_cores_of_this_machine_lie_between_none_and_all():
    idle = IdleCores(first_interval_s=0.2)
    assert 0.0 <= idle() <= len(os.sched_getaffinity(0)) + 1e-6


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
