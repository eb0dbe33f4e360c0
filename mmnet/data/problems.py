"""Bad input: what a reader or feature extractor found wrong, and the error that lists it all."""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from mmnet.errors import ConfigError

log = logging.getLogger(__name__)

OnBad = Literal["error", "skip"]


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a recording.

    Attributes:
        recording: the recording's id (``ball_base/exec_1/shake``) or the folder it would have been.
        path: the offending file or folder.
        expected: what was expected there, in words a user can act on.
        kind: ``missing`` (a file that is not there: always skipped, as the real CY101 lacks a few) or
            ``invalid`` (present but unreadable or malformed: an error unless ``on_bad=skip``).
    """

    recording: str
    path: Path
    expected: str
    kind: Literal["missing", "invalid"] = "invalid"

    def __str__(self) -> str:
        return f"{self.path}: {self.kind}; expected {self.expected}"

    def as_dict(self) -> dict[str, str]:
        return {
            "recording": self.recording,
            "path": str(self.path),
            "expected": self.expected,
            "kind": self.kind,
        }


class InvalidFile(ValueError):
    """A file that is present but not what the layout promises."""

    def __init__(self, path: Path, expected: str) -> None:
        self.path, self.expected = path, expected
        super().__init__(f"{path}: expected {expected}")

    def __reduce__(self):  # pickled with its own arguments (a fold's error crosses processes whole)
        return type(self), (self.path, self.expected)


class DatasetError(ValueError):
    """Invalid input data; the message names every offending path and what was expected."""

    def __init__(self, problems: Iterable[Problem], hint: str = "") -> None:
        self.problems, self.hint = list(problems), hint
        lines = [f"{len(self.problems)} invalid input(s):"] + [f"  {p}" for p in self.problems]
        if hint:
            lines.append(hint)
        super().__init__("\n".join(lines))

    def __reduce__(self):  # pickled with its own arguments (a fold's error crosses processes whole)
        return type(self), (self.problems, self.hint)


SKIP_HINT = "Fix or remove these files, or pass data.on_bad=skip to leave these recordings out."


def triage(problems: list[Problem], on_bad: OnBad) -> list[Problem]:
    """Decide what to do with the problems found.

    Missing files are always skipped with a warning naming them; invalid content raises unless
    ``on_bad == "skip"``.

    Returns:
        The problems whose recordings are skipped (all of them when nothing is raised).

    Raises:
        DatasetError: listing every invalid input, when ``on_bad == "error"``.
        ConfigError: for an unknown ``on_bad``.
    """
    if on_bad not in ("error", "skip"):
        raise ConfigError(f"data.on_bad must be 'error' or 'skip', got {on_bad!r}")
    invalid = [p for p in problems if p.kind == "invalid"]
    if invalid and on_bad == "error":
        raise DatasetError(invalid, SKIP_HINT)
    for p in problems:
        log.warning("skipping %s: %s", p.recording, p)
    return problems
