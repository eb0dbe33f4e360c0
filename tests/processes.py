"""Commands run in fresh processes without paying the interpreter's start-up each time.

A test of a command line (``python train.py ...``, a run killed and rerun) needs a process of its own:
its exit code, its output, a ``SIGKILL`` that ends it and nothing else. A new interpreter spends about
8 s of CPU importing torch, Lightning (which imports torchmetrics, torchvision and torch._dynamo) and
Hydra before the command does anything, and the suite starts dozens. Here each command runs in a
process forked from a server that imported those once per test worker (multiprocessing's
``forkserver``: the server is single-threaded, so no thread of the test worker, such as pytest-xdist's,
is copied in the middle of holding a lock). The script runs as ``__main__`` with its own ``sys.argv``,
working directory, environment and standard streams, and exits as the interpreter would.

What a fork cannot show is a command that fails to start in a clean interpreter; each entry point keeps
at least one test that starts it as a new one: ``train.py`` the second process of the DDP test (which
Lightning starts as ``python train.py ...``, `tests.test_train_entry`), ``predict.py``
(`tests.test_predict`), ``evaluate.py`` (`tests.report.test_report`) and ``export.py``
(`tests.test_export`).
"""

from __future__ import annotations

import multiprocessing
import os
import runpy
import subprocess
import sys
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path

PRELOAD = [
    "torch",
    "lightning",
    "hydra",
    "omegaconf",
    "librosa",
    "mmnet.run",
    "mmnet.predict",
    "mmnet.evaluate",
]
"""What the server imports once; a child imports anything else it needs itself."""

_CONTEXT = multiprocessing.get_context("forkserver")
_CONTEXT.set_forkserver_preload(PRELOAD)


def _child(function: Callable, args: tuple, cwd: str | None, env: dict, out: str, err: str) -> None:
    """In the forked process: standard streams to ``out`` and ``err``, ``cwd`` and ``env``, then
    ``function(*args)``."""
    for fd, path in ((1, out), (2, err)):
        handle = os.open(path, os.O_WRONLY | os.O_TRUNC)
        os.dup2(handle, fd)
        os.close(handle)
    sys.stdout = open(1, "w", encoding="utf-8", errors="backslashreplace", closefd=False)  # noqa: SIM115
    sys.stderr = open(2, "w", encoding="utf-8", errors="backslashreplace", buffering=1, closefd=False)  # noqa: SIM115
    if cwd is not None:
        os.chdir(cwd)
    os.environ.clear()
    os.environ.update(env)
    if "OMP_NUM_THREADS" in env:  # read by the OpenMP runtime once, when the server imported torch
        import torch

        torch.set_num_threads(int(env["OMP_NUM_THREADS"]))
    function(*args)


def call_in_fresh_process(
    function: Callable,
    *args,
    cwd: str | Path | None = None,
    env: Mapping[str, str] | None = None,
    timeout: float = 300,
) -> subprocess.CompletedProcess:
    """``function(*args)`` (picklable: a module-level function) in a forked process.

    The process gets ``env``, or this process's environment as it is now, as ``subprocess.run`` gives
    it (not the server's, which is the environment of the moment it started). Returns what
    ``subprocess.run(..., capture_output=True, text=True)`` would: the exit code (0 on return, a
    ``SystemExit``'s code, 1 for an uncaught exception, whose traceback is on stderr, ``-9`` after a
    ``SIGKILL``), stdout and stderr.

    Raises:
        subprocess.TimeoutExpired: the process ran past ``timeout`` seconds (it is killed).
    """
    name = getattr(function, "__name__", str(function))
    with tempfile.TemporaryDirectory(prefix="mmnet-process-") as folder:
        out, err = Path(folder, "stdout"), Path(folder, "stderr")
        out.touch()
        err.touch()
        process = _CONTEXT.Process(
            target=_child,
            args=(
                function,
                args,
                None if cwd is None else str(cwd),
                dict(os.environ if env is None else env),
                str(out),
                str(err),
            ),
        )
        process.start()
        process.join(timeout)
        if process.is_alive():
            process.kill()
            process.join()
            raise subprocess.TimeoutExpired(name, timeout)
        return subprocess.CompletedProcess(
            [name, *map(str, args)],
            process.exitcode,
            out.read_text(errors="backslashreplace"),
            err.read_text(errors="backslashreplace"),
        )


def _run_script(script: str, argv: list[str]) -> None:
    sys.argv = [script, *argv]
    sys.path.insert(0, str(Path(script).resolve().parent))  # as ``python script.py`` puts it first
    runpy.run_path(script, run_name="__main__")


def run_script(
    script: str | Path,
    *argv: str,
    cwd: str | Path | None = None,
    env: Mapping[str, str] | None = None,
    timeout: float = 300,
) -> subprocess.CompletedProcess:
    """``python script *argv`` in a fresh process (see the module docstring); returns as
    `call_in_fresh_process`, with ``args`` the command line."""
    done = call_in_fresh_process(_run_script, str(script), list(argv), cwd=cwd, env=env, timeout=timeout)
    done.args = ["python", str(script), *argv]
    return done
