"""The Makefile's install rule: a clone that has not installed itself into the environment, or whose
pyproject.toml, environment or editable install changed since, runs pip before training or testing; one
that has does not. Checked with ``make -n``, which prints the commands without running them."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PIP = "-m pip install -q -e '.[dev]'"

pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="needs GNU make")


def _commands(clone: Path, venv: Path, target: str) -> str:
    done = subprocess.run(
        ["make", "-n", target, f"VENV={venv}"], cwd=clone, capture_output=True, text=True, check=True
    )
    return done.stdout


def _newer(path: Path, than: Path) -> None:
    """Gives ``path`` a modification time a second after ``than``'s."""
    later = than.stat().st_mtime + 1
    os.utime(path, (later, later))


@pytest.fixture
def clone_and_venv(tmp_path: Path) -> tuple[Path, Path]:
    clone = tmp_path / "clone"
    clone.mkdir()
    for name in ("Makefile", "pyproject.toml"):
        shutil.copy2(ROOT / name, clone / name)
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    (venv / "pyvenv.cfg").write_text("home = /usr/bin\n")
    return clone, venv


def _record_install(clone: Path, venv: Path, *after: Path) -> Path:
    """Writes the record ``make`` keeps once pip has installed ``clone`` into ``venv``, a second after
    the newest of ``after``; returns its path."""
    record = clone / ".cache" / "installed" / str(venv.resolve()).replace("/", "_")
    record.parent.mkdir(parents=True)
    record.touch()
    _newer(record, max(after, key=lambda path: path.stat().st_mtime))
    return record


def test_a_new_clone_installs_and_an_installed_one_does_not(clone_and_venv):
    clone, venv = clone_and_venv
    for target in ("train", "test", "lint"):
        assert PIP in _commands(clone, venv, target), target
    _record_install(clone, venv, clone / "pyproject.toml", venv / "pyvenv.cfg")
    for target in ("train", "test", "lint"):
        assert PIP not in _commands(clone, venv, target), target
    assert PIP in _commands(clone, venv, "install")  # always


@pytest.mark.parametrize("changed", ["pyproject.toml", "environment", "editable install"])
def test_a_change_since_the_install_installs_again(clone_and_venv, changed):
    clone, venv = clone_and_venv
    finder = venv / "lib" / "python3.11" / "site-packages" / "__editable___mmnet_0_1_0_finder.py"
    finder.parent.mkdir(parents=True)
    finder.write_text("")  # another clone's install into the shared environment rewrites it
    paths = {
        "pyproject.toml": clone / "pyproject.toml",
        "environment": venv / "pyvenv.cfg",
        "editable install": finder,
    }
    record = _record_install(clone, venv, *paths.values())
    assert PIP not in _commands(clone, venv, "test")
    _newer(paths[changed], record)
    assert PIP in _commands(clone, venv, "test")
