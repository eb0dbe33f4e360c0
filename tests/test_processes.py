"""`tests.processes`: a command forked from the test server behaves as one run by ``subprocess``: its exit
code, its streams, its working directory and environment, a kill."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest
import torch

from tests.processes import call_in_fresh_process, run_script


def _report(code: int | None, message: str) -> None:
    print(f"out {message} {os.getcwd()} {os.environ.get('MMNET_PROCESS_TEST')} {torch.get_num_threads()}")
    print(f"err {message}", file=sys.stderr)
    if code is not None:
        sys.exit(code)


def _fail() -> None:
    raise KeyError("no such thing")


def _kill_myself() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def _sleep() -> None:
    import time

    time.sleep(60)


def test_a_forked_process_reports_as_a_subprocess_does(tmp_path, monkeypatch):
    monkeypatch.setenv("MMNET_PROCESS_TEST", "inherited")
    done = call_in_fresh_process(_report, None, "hello", cwd=tmp_path)
    assert done.returncode == 0
    assert done.stdout.split()[:4] == ["out", "hello", str(tmp_path), "inherited"]
    assert done.stderr.strip() == "err hello"
    env = {"MMNET_PROCESS_TEST": "replaced", "OMP_NUM_THREADS": "1", "PATH": os.environ["PATH"]}
    done = call_in_fresh_process(_report, 3, "bye", env=env)
    assert done.returncode == 3 and done.stdout.split()[3:] == ["replaced", "1"]
    failed = call_in_fresh_process(_fail)
    assert failed.returncode == 1 and "Traceback" in failed.stderr and "no such thing" in failed.stderr
    assert call_in_fresh_process(_kill_myself).returncode == -signal.SIGKILL
    with pytest.raises(subprocess.TimeoutExpired):
        call_in_fresh_process(_sleep, timeout=1)


def test_a_script_runs_as_main_with_its_arguments(tmp_path):
    script = tmp_path / "tool.py"
    script.write_text(
        "import sys\n"
        "if __name__ == '__main__':\n"
        "    print(sys.argv[0], *sys.argv[1:], sys.path[0])\n"
        "    sys.exit(int(sys.argv[1]))\n"
    )
    done = run_script(script, "4", "two words", cwd=tmp_path)
    assert done.returncode == 4
    assert done.stdout.split() == [str(script), "4", "two", "words", str(tmp_path)]
    assert done.args == ["python", str(script), "4", "two words"]
