"""What the generators share: running their jobs (in worker processes or in this one, under a progress
bar), the lock that lets parallel sweep jobs generate a fresh root once, the check that they write
only into folders mmnet generated, and the settings mark of the generators that keep their settings
apart from their manifest."""

from __future__ import annotations

import fcntl
import json
import logging
import multiprocessing
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TypeVar

from omegaconf import DictConfig

from mmnet.data.problems import DatasetError, Problem
from mmnet.files import write_json

log = logging.getLogger(__name__)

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


def generates(data: DictConfig) -> bool:
    """Whether a run generates its data when absent: only a synthetic data config does (``synthetic: true``,
    with ``generate`` settings). ``generate`` settings on a real dataset, such as an experiment's, are
    ignored with a warning: ``data=cy101`` never generates. (Configs saved before ``synthetic`` existed
    count as synthetic when they have ``generate`` settings.)"""
    synthetic = data.get("synthetic")
    if synthetic is None or synthetic:
        return data.generate is not None
    if data.generate is not None:
        log.warning(
            "data=%s is real data (data.synthetic=false): data.generate is ignored, nothing generated in %s",
            data.name,
            data.root,
        )
    return False


def check_ours(root: Path, marker: str) -> None:
    """Refuse to write a synthetic dataset into a folder mmnet did not generate.

    mmnet generates only into an absent or empty folder, or one holding ``marker``: the manifest that each
    generator writes before any recording. Real recordings are never written over.

    Raises:
        DatasetError: naming ``root`` when it is a file, or a folder with other content and no ``marker``.
    """
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise DatasetError([Problem(str(root), root, "a folder to generate synthetic data into")])
    if root.is_dir() and any(root.iterdir()) and not (root / marker).is_file():
        expected = (
            f"an empty folder, or one that mmnet generated (it holds a {marker}): this folder holds other "
            "files, and mmnet never writes into a dataset it did not generate"
        )
        raise DatasetError(
            [Problem(str(root), root, expected)],
            hint="For real data pick its data config (data=cy101, data=cereal, data=bottles), which never "
            "generates; for synthetic data point data.root (or --out) at a new folder.",
        )


def marked_with(root: Path, marker: str, settings: Mapping) -> bool:
    """Whether ``root/marker`` holds ``settings`` (compared as JSON, where tuples are lists)."""
    path = Path(root) / marker
    return path.is_file() and json.loads(path.read_text()) == json.loads(json.dumps(settings))


def claim_folder(root: Path, marker: str, settings: Mapping) -> None:
    """Make ``root`` a folder that a generator writes into with ``settings``: checked as ours
    (`check_ours`), created, and marked with ``settings`` in ``marker``, before any recording.

    Raises:
        DatasetError: ``root`` holds files mmnet did not generate.
        ValueError: ``root`` is marked with other settings (naming them).
    """
    root = Path(root)
    check_ours(root, marker)
    if (root / marker).is_file() and not marked_with(root, marker, settings):
        made = json.loads((root / marker).read_text())
        raise ValueError(
            f"{root} holds synthetic data made with other settings ({made.get('generator')} "
            f"{made.get('settings')}); choose another --out or delete it"
        )
    root.mkdir(parents=True, exist_ok=True)
    write_json(root / marker, settings)


@contextmanager
def generation_lock(root: Path) -> Iterator[None]:
    """Hold ``.<root name>.synth.lock`` beside ``root`` exclusively: of parallel jobs on a fresh root, one
    generates, the others wait. The lock lives outside the dataset, so nothing but data is left in it."""
    root = Path(root)
    with (root.parent / f".{root.name}.synth.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
