"""Run independent pieces of work (a run's folds) at once, each in a forked process of its own.

Why processes and not more threads: the models here train on batches of a few recordings, whose
operations are too small for intra-op threads to pay (on the project's 2-core CPU a fold took 147 s with
one torch thread and 123 s with two), and processes whose threads outnumber the cores stall each other
at every parallel region. Two folds of one thread each, at once, get both cores' work done.

A piece runs in a process forked for it alone, so it inherits what the parent prepared (memory-mapped
features, the composed config) without copying it, and returns its memory when it ends. Its result comes
back through a queue; an exception in a piece stops the others and is raised again here, with its own
type (a `~mmnet.data.problems.DatasetError` stays one); a piece whose process dies without a result (killed,
out of memory) is an error naming it. On Linux each process is killed with its parent, so a killed run
leaves no fold training on behind it; the rerun resumes it as it resumes any fold.

With ``other_tasks`` given, a piece beyond the first running one starts only while no other job's
tasks are runnable (`OtherTasks`, from ``/proc/loadavg``): beside another job that keeps the cores busy,
pieces run one at a time and each gets a larger share of a core, rather than every process of both jobs
getting half of one. Each piece still runs in its own one-thread process, so what it computes does not
depend on when it starts.
"""

from __future__ import annotations

import ctypes
import logging
import multiprocessing
import pickle
import queue
import signal
import sys
import time
import traceback
from collections.abc import Callable, Hashable, Sequence
from typing import TypeVar

import torch
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

log = logging.getLogger(__name__)

K = TypeVar("K", bound=Hashable)
R = TypeVar("R")

_PR_SET_PDEATHSIG = 1


OTHER_TASKS_TO_WAIT = 0.5
"""Runnable tasks besides this run's (averaged by `OtherTasks`) from which another piece waits."""
RECHECK_S = 5.0
"""How long to wait for a result before counting the other tasks again, while a piece waits."""


class OtherTasks:
    """How many tasks besides the caller are runnable on the machine: the running count of
    ``/proc/loadavg`` (tasks running or waiting for a core, every process's threads) averaged over
    ``samples`` reads ``interval_s`` apart, less the reader itself. A fold of this run counts as one
    while it trains, so the caller subtracts its own. Unlike idle time, the count still tells a busy
    machine from one that this run's own pieces fill. Where the file is missing (not Linux) it is 0, so
    nothing waits."""

    def __init__(self, samples: int = 10, interval_s: float = 0.1, loadavg: str = "/proc/loadavg") -> None:
        self.samples, self.interval_s, self.loadavg = samples, interval_s, loadavg

    def __call__(self) -> float:
        counts = []
        for i in range(self.samples):
            if i:
                time.sleep(self.interval_s)
            try:
                with open(self.loadavg, encoding="ascii") as handle:
                    counts.append(int(handle.read().split()[3].split("/")[0]))
            except (OSError, IndexError, ValueError):
                return 0.0
        return max(0.0, sum(counts) / len(counts) - 1)


def quickest_workers(pieces: int, cores: int) -> int:
    """The fewest one-thread processes at once, from ``cores`` to twice as many (and at most
    ``pieces``), that finish ``pieces`` equal pieces soonest on ``cores`` cores, when a round of ``n``
    pieces takes ``max(1, n / cores)`` piece-times. Five folds on two cores: three at once, then two
    (2.5 fold-times), rather than two, two and one (3.0), where the last would train alone beside an
    idle core."""
    if pieces <= cores:
        return max(1, pieces)

    def makespan(workers: int) -> float:
        full, rest = divmod(pieces, workers)
        return full * max(1.0, workers / cores) + (max(1.0, rest / cores) if rest else 0.0)

    return min(range(cores, min(pieces, 2 * cores) + 1), key=lambda w: (makespan(w), w))


def run_forked(
    work: Callable[[K], R],
    items: Sequence[K],
    workers: int,
    label: str,
    progress: bool,
    other_tasks: Callable[[], float] | None = None,
) -> dict[K, R]:
    """``{item: work(item)}`` with at most ``workers`` items running at once, each in a forked process
    with one torch thread.

    One thread, because GNU OpenMP (torch's intra-op threads) cannot start threads in a process forked
    from one that has used them: such a child hangs at its first parallel region. With one thread torch
    never enters one.

    Args:
        work: called in the child; it and what it refers to are inherited by the fork, never pickled
            (only its result is).
        items: the pieces, e.g. fold indices.
        workers: processes at once (at least 1).
        label: what the progress bar counts (``"folds"``).
        progress: show a bar of finished pieces.
        other_tasks: when given (e.g. an `OtherTasks`), a piece starts beside others already running only
            while the runnable tasks it counts, less the pieces running, stay under
            `OTHER_TASKS_TO_WAIT`; otherwise up to ``workers`` start at once.

    Raises:
        whatever ``work`` raised for the first piece that failed (the others are stopped);
        RuntimeError: for a piece whose process ended without a result.
    """
    context = multiprocessing.get_context("fork")
    results: multiprocessing.Queue = context.Queue()
    waiting, running, done = list(items), {}, {}
    columns = (
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
    told = False
    with Progress(*columns, disable=not progress) as bar:
        task = bar.add_task(f"{label}, up to {workers} at once", total=len(items))
        try:
            while waiting or running:
                while waiting and len(running) < workers:
                    if running and other_tasks is not None and _busy(other_tasks, len(running)):
                        if not told:
                            log.info("another job keeps the machine busy: %s start one at a time", label)
                            told = True
                        break
                    item = waiting.pop(0)
                    process = context.Process(target=_child, args=(work, item, results), daemon=True)
                    process.start()
                    running[item] = process
                patience = RECHECK_S if waiting and len(running) < workers else None
                message = _next_result(results, running, patience)
                if message is None:
                    continue
                item, ok, payload = message
                running.pop(item).join()
                if not ok:
                    raise payload
                done[item] = payload
                bar.advance(task)
        finally:
            for process in running.values():
                process.kill()
                process.join()
    return done


def _busy(other_tasks: Callable[[], float], running: int) -> bool:
    """Whether tasks other than this run's ``running`` pieces keep the machine busy."""
    return other_tasks() - running >= OTHER_TASKS_TO_WAIT


def _next_result(results: multiprocessing.Queue, running: dict, patience: float | None) -> tuple | None:
    """The next ``(item, ok, result or exception)``; a process that ended without one is an error. None
    when ``patience`` seconds passed without one (None: wait as long as it takes)."""
    deadline = None if patience is None else time.monotonic() + patience
    while True:
        wait = 1.0 if deadline is None else min(1.0, max(0.0, deadline - time.monotonic()))
        try:
            return results.get(timeout=wait)
        except queue.Empty:
            for item, process in running.items():
                if process.exitcode is not None:  # ended; its message may still be in the pipe
                    try:
                        return results.get(timeout=1.0)
                    except queue.Empty:
                        reason = _describe_exit(process.exitcode)
                        return (
                            item,
                            False,
                            RuntimeError(f"{item!r}: its process ended without a result ({reason})"),
                        )
            if deadline is not None and time.monotonic() >= deadline:
                return None


def _describe_exit(code: int) -> str:
    if code < 0:
        return f"killed by {signal.Signals(-code).name}"
    return f"exit status {code}"


def _child(work: Callable, item, results: multiprocessing.Queue) -> None:
    _die_with_parent()
    torch.set_num_threads(1)
    try:
        message = (item, True, work(item))
    except BaseException as error:  # noqa: BLE001 (every failure goes back to the parent)
        log.debug("%r failed:\n%s", item, traceback.format_exc())
        message = (item, False, _picklable(error, traceback.format_exc()))
    results.put(message)
    results.close()
    results.join_thread()


def _picklable(error: BaseException, trace: str) -> BaseException:
    """``error`` itself when pickling gives it back (same type, same message), else a RuntimeError with its
    traceback's text."""
    try:
        copy = pickle.loads(pickle.dumps(error))
        if type(copy) is type(error) and str(copy) == str(error):
            return error
    except Exception:  # noqa: BLE001 (any failure to pickle)
        pass
    return RuntimeError(trace)


def _die_with_parent() -> None:
    """Ask Linux to kill this process when its parent dies (elsewhere, a no-op)."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
