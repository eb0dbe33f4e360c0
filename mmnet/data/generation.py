"""What the generators share: running their jobs (in worker processes or in this one, under a progress
bar) and the lock that lets parallel sweep jobs generate a fresh root once."""

from __future__ import annotations

import fcntl
import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TypeVar

J = TypeVar("J")
R = TypeVar("R")


def run_jobs(
    fn: Callable[[J], R], jobs: Sequence[J], workers: int, label: str, progress: bool, chunksize: int = 1
) -> Iterator[R]:
    """Yield ``fn(job)`` for every job as it completes (in completion order with workers).

    Args:
        fn: a module-level function (workers are forked processes).
        jobs: its arguments, one per job.
        workers: processes; 1 or fewer (or a single job) runs here, in order.
        label: the progress bar's description.
        progress: show a rich progress bar.
        chunksize: jobs handed to a worker at a time.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn, TimeRemainingColumn

    columns = (
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns, disable=not progress) as bar:
        task = bar.add_task(label, total=len(jobs))
        if workers <= 1 or len(jobs) <= 1:
            for job in jobs:
                yield fn(job)
                bar.advance(task)
            return
        with multiprocessing.get_context("fork").Pool(workers) as pool:
            for result in pool.imap_unordered(fn, jobs, chunksize=chunksize):
                yield result
                bar.advance(task)


@contextmanager
def generation_lock(root: Path) -> Iterator[None]:
    """Hold ``root/.synth.lock`` exclusively: of parallel jobs on a fresh root, one generates, others wait."""
    with (root / ".synth.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
