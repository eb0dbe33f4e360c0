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
"""

from __future__ import annotations

import ctypes
import logging
import multiprocessing
import pickle
import queue
import signal
import sys
import traceback
from collections.abc import Callable, Hashable, Sequence
from typing import TypeVar

import torch
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

log = logging.getLogger(__name__)

K = TypeVar("K", bound=Hashable)
R = TypeVar("R")

_PR_SET_PDEATHSIG = 1


def run_forked(
    work: Callable[[K], R], items: Sequence[K], workers: int, label: str, progress: bool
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
    with Progress(*columns, disable=not progress) as bar:
        task = bar.add_task(f"{label}, {workers} at once", total=len(items))
        try:
            while waiting or running:
                while waiting and len(running) < workers:
                    item = waiting.pop(0)
                    process = context.Process(target=_child, args=(work, item, results), daemon=True)
                    process.start()
                    running[item] = process
                item, ok, payload = _next_result(results, running)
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


def _next_result(results: multiprocessing.Queue, running: dict) -> tuple:
    """The next ``(item, ok, result or exception)``; a process that ended without one is an error."""
    while True:
        try:
            return results.get(timeout=1.0)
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
