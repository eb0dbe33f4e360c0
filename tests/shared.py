"""Data that the test session generates once, also when pytest-xdist splits it among workers."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import pytest
from filelock import FileLock


def generated_once(
    tmp_path_factory: pytest.TempPathFactory, name: str, build: Callable[[Path], None]
) -> Path:
    """``<session temp>/<name>`` (``name`` may hold a ``/``), built by ``build(path)`` the first time any
    worker asks for it.

    Alone, the session's own temporary folder holds it; under pytest-xdist, the folder shared by the
    workers (the parent of each worker's), with a file lock so that one worker builds while the others
    wait. A finished build leaves ``<name>.done``; a build that failed leaves none and is tried again.
    """
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent
    path = base / name
    path.parent.mkdir(parents=True, exist_ok=True)
    done = path.with_name(f"{path.name}.done")
    with FileLock(str(path.with_name(f"{path.name}.lock"))):
        if not done.exists():
            build(path)
            done.touch()
    return path
