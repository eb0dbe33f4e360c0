"""Parsers of the cereal layout's text files (see `mmnet.data.cereal.layout`); each names path and line.

Line numbers count from 1 at the file's first line (the header of a .tsv).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from mmnet.data.problems import InvalidFile

AUDIO_TIMES_HEADER = ("first_sample", "time_s")
POSES_HEADER = ("time_s", "object", "x", "y", "z", "qw", "qx", "qy", "qz")
QUATERNION_TOLERANCE = 0.01
"""Largest accepted deviation of a quaternion's norm from 1 (the tracker's output is normalised)."""

_ASS_TIME = re.compile(r"^(\d+):([0-5]?\d):([0-5]?\d(?:\.\d+)?)$")


def _lines(path: Path, encoding: str = "utf-8") -> list[tuple[int, str]]:
    """(line number, text) of the non-blank lines."""
    try:
        text = path.read_text(encoding=encoding)
    except UnicodeDecodeError as error:
        raise InvalidFile(path, f"UTF-8 text ({error})") from None
    return [(n, line.rstrip("\r\n")) for n, line in enumerate(text.splitlines(), 1) if line.strip()]


def _table(path: Path, header: tuple[str, ...]) -> list[tuple[int, list[str]]]:
    """The tab-separated rows after the header, each with its line number and exactly len(header) fields."""
    lines = _lines(path)
    if not lines or tuple(f.strip() for f in lines[0][1].split("\t")) != header:
        found = repr(lines[0][1]) if lines else "an empty file"
        wanted = "\t".join(header)
        raise InvalidFile(path, f"the header line {wanted!r}, found {found}")
    rows = []
    for n, line in lines[1:]:
        fields = line.split("\t")
        if len(fields) != len(header):
            raise InvalidFile(path, f"{len(header)} tab-separated fields on line {n}, found {len(fields)}")
        rows.append((n, [f.strip() for f in fields]))
    return rows


def _number(path: Path, n: int, column: str, text: str, kind: type = float) -> float:
    try:
        value = kind(text)
    except ValueError:
        raise InvalidFile(path, f"a number in column {column} on line {n}, found {text!r}") from None
    if not np.isfinite(value):
        raise InvalidFile(path, f"a finite number in column {column} on line {n}, found {text!r}")
    return value


def read_audio_blocks(path: Path, n_samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Read ``audio_timestamps.tsv``.

    Args:
        n_samples: samples per channel in the wav the blocks index.

    Returns:
        ``first_sample`` ``[B]`` int64, strictly increasing within ``[0, n_samples)``, and ``time_s`` ``[B]``
        float64 seconds, strictly increasing.
    """
    rows = _table(path, AUDIO_TIMES_HEADER)
    if not rows:
        raise InvalidFile(path, "at least one block line after the header")
    first = np.array([_number(path, n, "first_sample", f[0], int) for n, f in rows], dtype=np.int64)
    times = np.array([_number(path, n, "time_s", f[1]) for n, f in rows], dtype=np.float64)
    for values, name in ((first, "first_sample"), (times, "time_s")):
        if (bad := np.flatnonzero(np.diff(values) <= 0)).size:
            raise InvalidFile(path, f"{name} increasing on line {rows[bad[0] + 1][0]}")
    if (bad := np.flatnonzero((first < 0) | (first >= n_samples))).size:
        raise InvalidFile(
            path, f"first_sample within the wav's {n_samples} samples on line {rows[bad[0]][0]}"
        )
    return first, times


def read_pose_table(path: Path) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Read ``poses.tsv``.

    Returns:
        Per object name: ``times_s`` ``[F]`` float64 (strictly increasing), ``position_m`` ``[F, 3]`` and
        unit ``quaternion`` ``[F, 4]`` (w, x, y, z) float64, ``F >= 2``.
    """
    rows: dict[str, list[tuple[int, list[float]]]] = {}
    for n, fields in _table(path, POSES_HEADER):
        values = [_number(path, n, c, f) for c, f in zip(POSES_HEADER, fields, strict=True) if c != "object"]
        norm = float(np.linalg.norm(values[4:]))
        if abs(norm - 1.0) > QUATERNION_TOLERANCE:
            raise InvalidFile(path, f"a unit quaternion (qw, qx, qy, qz) on line {n}, its norm is {norm:.4f}")
        if not fields[1]:
            raise InvalidFile(path, f"an object name on line {n}")
        rows.setdefault(fields[1], []).append((n, values))
    if not rows:
        raise InvalidFile(path, "pose lines after the header")
    tracks = {}
    for name, object_rows in sorted(rows.items()):
        if len(object_rows) < 2:
            raise InvalidFile(path, f"at least 2 frames of {name!r}, found {len(object_rows)}")
        table = np.array([values for _, values in object_rows], dtype=np.float64)
        if (bad := np.flatnonzero(np.diff(table[:, 0]) <= 0)).size:
            line = object_rows[bad[0] + 1][0]
            raise InvalidFile(path, f"time_s of {name!r} increasing on line {line}")
        tracks[name] = (table[:, 0], table[:, 1:4], table[:, 4:8])
    return tracks


def ass_time_s(text: str) -> float | None:
    """``H:MM:SS.cc`` -> seconds; None when ``text`` is not such a time."""
    match = _ASS_TIME.match(text.strip())
    if match is None:
        return None
    hours, minutes, seconds = match.groups()
    return 3600.0 * int(hours) + 60.0 * int(minutes) + float(seconds)


def parse_ass(path: Path) -> list[tuple[int, float, float, str]]:
    """The ``Dialogue:`` lines of an .ass file's ``[Events]`` section.

    Returns:
        (line number, start in s, end in s, raw text) per Dialogue line, times as written (from the video's
        first frame). Texts are not checked here.

    Raises:
        InvalidFile: without an ``[Events]`` section, a ``Format:`` line naming Start, End and Text (last)
            before the first Dialogue line, or on a Dialogue line with too few fields or a bad time.
    """
    section, columns, events, seen = "", None, [], False
    for n, line in _lines(path, encoding="utf-8-sig"):
        stripped = line.strip()
        if stripped.startswith("[") and stripped.endswith("]"):
            section = stripped[1:-1].strip().lower()
            seen |= section == "events"
            continue
        if section != "events":
            continue
        key, sep, value = stripped.partition(":")
        key = key.strip().lower()
        if not sep or key not in ("format", "dialogue"):
            continue  # Comment:, Picture:, Sound: ... lines and ';' comments carry no labels
        if key == "format":
            columns = [c.strip().lower() for c in value.split(",")]
            if not {"start", "end", "text"} <= set(columns) or columns[-1] != "text":
                raise InvalidFile(path, f"a Format line naming Start, End and Text (last) on line {n}")
            continue
        if columns is None:
            raise InvalidFile(path, f"a Format line in [Events] before the Dialogue on line {n}")
        fields = value.split(",", len(columns) - 1)
        if len(fields) != len(columns):
            raise InvalidFile(path, f"{len(columns)} comma-separated fields on line {n}, found {len(fields)}")
        times = [ass_time_s(fields[columns.index(c)]) for c in ("start", "end")]
        if None in times:
            raise InvalidFile(path, f"Start and End times H:MM:SS.cc on line {n}")
        events.append((n, times[0], times[1], fields[-1]))
    if not seen:
        raise InvalidFile(path, "an [Events] section (Advanced SubStation Alpha subtitles)")
    if columns is None:
        raise InvalidFile(path, "a Format line in the [Events] section")
    return events
