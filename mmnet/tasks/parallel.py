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

With ``idle_cores`` given, a piece beyond the first running one starts only once the machine has an
idle core (`IdleCores`: measured from ``/proc/stat``): beside another job that already keeps the cores
busy, pieces run one at a time and each gets a larger share of a core, rather than every process of
both jobs getting half of one. Each piece still runs in its own one-thread process, so what it computes
does not depend on when it starts.
"""

from __future__ import annotations

import ctypes
import logging
import multiprocessing
import os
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


IDLE_TO_START = 0.5
"""Idle cores (averaged over `IdleCores`' last interval) the machine needs before another piece starts: half
a core, so that a light background process does not hold back a fold while another job's full cores do."""
RECHECK_S = 5.0
"""How long to wait for a result before measuring the idle cores again, while a piece waits for one."""


class IdleCores:
    """How many of this process's cores (its CPU affinity) sat idle since the previous call, from their
    idle and iowait time in ``/proc/stat``; the first call measures over ``first_interval_s``. Where the
    file is missing (not Linux) every call returns the core count, so nothing waits."""

    def __init__(self, first_interval_s: float = 1.0, stat: str = "/proc/stat") -> None:
        self.first_interval_s, self.stat = first_interval_s, stat
        self.cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
        self.previous: tuple[float, float] | None = None

    def __call__(self) -> float:
        if self.previous is None:
            self.previous = self._read()
            time.sleep(self.first_interval_s if self.previous is not None else 0.0)
        now = self._read()
        if now is None or self.previous is None:
            return float(len(self.cores) if self.cores else os.cpu_count() or 1)
        (idle_before, total_before), (idle, total) = self.previous, now
        self.previous = now
        return len(self.cores) * (idle - idle_before) / max(total - total_before, 1e-9)

    def _read(self) -> tuple[float, float] | None:
        """``(idle + iowait, all)`` clock ticks of this process's cores, summed; None without the file or
        without a line for those cores."""
        try:
            with open(self.stat, encoding="ascii") as handle:
                lines = [line.split() for line in handle if line.startswith("cpu") and line[3].isdigit()]
        except OSError:
            return None
        if self.cores is None:
            self.cores = [int(fields[0][3:]) for fields in lines]
        mine = set(self.cores)
        ticks = [[float(v) for v in fields[1:9]] for fields in lines if int(fields[0][3:]) in mine]
        if not ticks:
            return None
        # user nice system idle iowait irq softirq steal
        return sum(t[3] + t[4] for t in ticks), sum(sum(t) for t in ticks)


def run_forked(
    work: Callable[[K], R],
    items: Sequence[K],
    workers: int,
    label: str,
    progress: bool,
    idle_cores: Callable[[], float] | None = None,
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
        idle_cores: when given (e.g. an `IdleCores`), a piece starts beside others already running only
            while it returns at least `IDLE_TO_START`; otherwise up to ``workers`` start at once.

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
                    if running and idle_cores is not None and idle_cores() < IDLE_TO_START:
                        if not told:
                            log.info("no idle core: %s start one at a time while the machine is busy", label)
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
