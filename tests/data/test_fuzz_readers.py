"""Fuzzing the readers: whatever the bytes, a reader returns valid data or raises mmnet's own error naming
the file (`InvalidFile` for one file, `DatasetError` for a dataset's manifest), never another exception.

Each reader gets ``FUZZ_EXAMPLES`` generated inputs in the default test run and ``SLOW_EXAMPLES`` under
``-m slow``: text shaped like the format with some fields broken, and raw bytes.
"""

from __future__ import annotations

import struct
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mmnet.data.bottles.layout import MANIFEST, find_clips
from mmnet.data.cereal.labels import parse_ass, read_pose_table
from mmnet.data.cy101.layout import read_audio, read_torques
from mmnet.data.problems import DatasetError, InvalidFile
from mmnet.data.wav import wav_truncation

FUZZ_EXAMPLES = 40
SLOW_EXAMPLES = 2000

NUMBER = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**20), 10**20).map(str),
    st.sampled_from(["", "-", "1e", "nan", "0x10", "1,5", " "]),
    st.text(max_size=4),
)


def _lines(
    fields: st.SearchStrategy[str], n_fields: st.SearchStrategy[int], sep: str
) -> st.SearchStrategy[str]:
    line = n_fields.flatmap(lambda n: st.lists(fields, min_size=n, max_size=n)).map(sep.join)
    return st.lists(line, max_size=12).map("\n".join)


TORQUE_TEXT = _lines(NUMBER, st.integers(0, 10), "\t")
POSE_TEXT = st.builds(
    lambda rows: "object\ttime_s\tx\ty\tz\tqw\tqx\tqy\tqz\n" + rows,
    _lines(st.one_of(NUMBER, st.sampled_from(["milk_1", "cup_1"])), st.integers(7, 10), "\t"),
)
ASS_TEXT = st.builds(
    lambda head, rows: head + rows,
    st.sampled_from(["", "[Events]\n", "[Events]\nFormat: Layer, Start, End, Style, Text\n"]),
    _lines(
        st.one_of(
            st.sampled_from(["Dialogue: 0", "0:00:01.00", "9:99:99.9", "open milk box"]), st.text(max_size=8)
        ),
        st.integers(1, 6),
        ",",
    ),
)
MANIFEST_TEXT = st.builds(
    lambda rows: "file,content,fill,action,trial\n" + rows,
    _lines(
        st.one_of(st.sampled_from(["pill", "1/4", "yaw", "3", "../x.wav", "a.wav"]), NUMBER),
        st.integers(0, 7),
        ",",
    ),
)


def _wav_bytes(head: bytes, declared: int, body: bytes) -> bytes:
    fmt = struct.pack("<4sIHHIIHH", b"fmt ", 16, 1, 1, 44100, 88200, 2, 16)
    return (
        b"RIFF"
        + struct.pack("<I", 4 + len(fmt) + 8 + len(body))
        + b"WAVE"
        + fmt
        + head[:4].ljust(4, b"x")
        + struct.pack("<I", declared)
        + body
    )


WAV_BYTES = st.one_of(
    st.binary(max_size=200),
    st.builds(
        _wav_bytes,
        st.sampled_from([b"data", b"LIST", b"junk"]),
        st.integers(0, 2**32 - 1),
        st.binary(max_size=200),
    ),
)


def _on_file(content: bytes | str, name: str, read: Callable[[Path], object]) -> object:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / name
        path.write_bytes(content.encode("utf-8", "surrogatepass") if isinstance(content, str) else content)
        try:
            return read(path)
        except InvalidFile as error:
            message = str(error)
        assert str(path) in message  # noqa: PT017 (any input may be valid or not: no pytest.raises)
        return None


def _torques(path: Path) -> None:
    t_s, torques = read_torques(path)
    assert torques.ndim == 2 and torques.shape[1] == 7 and len(t_s) == len(torques)
    assert np.isfinite(torques).all() and np.isfinite(t_s).all()


def _audio(path: Path) -> None:
    assert wav_truncation(path) is None or isinstance(wav_truncation(path), str)
    samples, rate = read_audio(path)
    assert samples.ndim == 1 and samples.size > 0 and rate > 0


def _poses(path: Path) -> None:
    for times, positions, quaternions in read_pose_table(path).values():
        assert len(times) >= 2 and np.all(np.diff(times) > 0)
        assert positions.shape == (len(times), 3) and quaternions.shape == (len(times), 4)


def _ass(path: Path) -> None:
    for n, start, end, text in parse_ass(path):
        assert n >= 1 and start >= 0 and end >= 0 and isinstance(text, str)


def _manifest(root: Path) -> None:
    try:
        clips = find_clips(root)
    except DatasetError as error:
        message = str(error)
        assert str(root / MANIFEST) in message  # noqa: PT017 (any input may be valid or not)
        return
    assert all(c.path.parent == root or root in c.path.parents for c in clips)


CASES = {
    "cy101 torques": (TORQUE_TEXT, "ttrq0.txt", _torques),
    "cy101 wav": (WAV_BYTES, "x.wav", _audio),
    "cereal poses": (POSE_TEXT, "poses.tsv", _poses),
    "cereal .ass labels": (ASS_TEXT, "labels.ass", _ass),
}


def _fuzz(case: str, examples: int) -> None:
    inputs, name, check = CASES.get(case, (MANIFEST_TEXT, MANIFEST, None))

    @settings(
        max_examples=examples, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
    )
    @given(inputs)
    def run(content):
        if check is None:  # the bottle manifest is read from its dataset root
            _on_file(content, MANIFEST, lambda path: _manifest(path.parent))
        else:
            _on_file(content, name, check)

    run()


@pytest.mark.parametrize("case", [*CASES, "bottles manifest"])
def test_readers_return_valid_data_or_name_the_file(case):
    _fuzz(case, FUZZ_EXAMPLES)


@pytest.mark.slow
@pytest.mark.parametrize("case", [*CASES, "bottles manifest"])
def test_readers_return_valid_data_or_name_the_file_at_length(case):
    _fuzz(case, SLOW_EXAMPLES)
