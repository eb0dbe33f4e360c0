"""The bottles reader (`mmnet.data.bottles.layout`): round trip, labels, and every kind of bad input."""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import numpy as np
import pytest
import soundfile

from mmnet.data.bottles.layout import (
    ACTIONS,
    MANIFEST,
    BottleClip,
    InvalidFile,
    clip_file,
    find_clips,
    read_clip,
    validate,
)
from mmnet.data.medicines import CONTENT_FILLS, CONTENTS, EMPTY_FILL, FILLS
from mmnet.data.problems import DatasetError

from .test_synth import tiny_bottles_root

HEADER = "file,content,fill,action,trial\n"
ROWS = (
    "pill/1of4/shake/01.wav,pill,1/4,shake,1",
    "tablet/1of4/shake/01.wav,tablet,1/4,shake,1",
    "empty/0/yaw/01.wav,empty,0,yaw,1",
    "red_dates/3of4/roll/01.wav,red dates,3/4,roll,1",
)


@pytest.fixture(scope="session")
def bottles_root(tmp_path_factory) -> Path:
    """Do not modify."""
    return tiny_bottles_root(tmp_path_factory)


@pytest.fixture
def small(bottles_root, tmp_path) -> Path:
    """A private root of the four clips in `ROWS`, for tests that damage files."""
    root = tmp_path / "root"
    for row in ROWS:
        file = row.split(",")[0]
        (root / file).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(bottles_root / file, root / file)
    (root / MANIFEST).write_text(HEADER + "\n".join(ROWS) + "\n")
    return root


def _clip(root: Path, file: str) -> BottleClip:
    return next(c for c in find_clips(root) if c.path == root / file)


def _write(root: Path, file: str, samples: np.ndarray, rate: int = 16000) -> Path:
    path = root / file
    soundfile.write(str(path), samples, rate, subtype="PCM_16")
    return path


def test_constants():
    assert len(CONTENTS) == 12 and len(ACTIONS) == 4 and FILLS == ("1/4", "2/4", "3/4")
    assert len(CONTENT_FILLS) == 34 == 11 * 3 + 1 and len(set(CONTENT_FILLS)) == 34
    assert CONTENT_FILLS[:4] == ("alcohol 1/4", "alcohol 2/4", "alcohol 3/4", "capsule 1/4")
    assert "empty" in CONTENT_FILLS and not any(c.startswith("empty ") for c in CONTENT_FILLS)
    assert clip_file("cicada slough", "2/4", "pitch", 7) == "cicada_slough/2of4/pitch/07.wav"
    assert clip_file("empty", EMPTY_FILL, "yaw", 20) == "empty/0/yaw/20.wav"


def test_round_trip(bottles_root):
    clips, problems = validate(find_clips(bottles_root))
    assert problems == [] and len(clips) == 136
    assert sorted({c.content_fill for c in clips}) == sorted(CONTENT_FILLS)
    for content in CONTENTS:
        n = sum(c.content == content for c in clips)
        assert n == (4 if content == "empty" else 12), content
    for clip in clips:
        assert clip.path == bottles_root / clip_file(clip.content, clip.fill, clip.action, clip.trial)
        assert clip.id == str(clip.path.relative_to(bottles_root).with_suffix(""))
        assert (clip.sample_rate, clip.n_samples, clip.duration_s, clip.trial) == (16000, 96000, 6.0, 1)
    samples, rate = read_clip(clips[0])
    assert samples.dtype == np.float32 and samples.shape == (96000,) and rate == 16000
    assert 0.0 < np.abs(samples).max() < 1.0
    with pytest.raises(ValueError, match="validate"):
        _ = find_clips(bottles_root)[0].duration_s


def test_the_manifest_decides_names_and_order(small):
    renamed = small / "recordings" / "take 1.wav"
    renamed.parent.mkdir()
    (small / ROWS[1].split(",")[0]).rename(renamed)
    lines = [ROWS[2], "recordings/take 1.wav,tablet,1/4,shake,1", ROWS[0]]
    (small / MANIFEST).write_text(HEADER + "\n".join(lines) + "\n\n")
    clips, problems = validate(find_clips(small))
    assert problems == []
    assert [c.id for c in clips] == ["empty/0/yaw/01", "tablet/1of4/shake/01", "pill/1of4/shake/01"]
    assert clips[1].path == renamed


def test_missing_clip_is_skipped_with_a_warning(small, caplog):
    (small / ROWS[0].split(",")[0]).unlink()
    with caplog.at_level(logging.WARNING):
        clips, problems = validate(find_clips(small))
    assert len(clips) == 3
    assert [(p.kind, p.recording) for p in problems] == [("missing", "pill/1of4/shake/01")]
    assert "pill/1of4/shake/01.wav" in caplog.text


QUIET = np.full(96000, 0.01)
DAMAGE = {  # what to write over a clip, and what the error must say
    "short": (QUIET[: 5 * 16000], r"at least 6 s .*found 5\.000 s \(too short\)"),
    "silent": (np.zeros(96000), "silent"),
    "clipped": (
        np.r_[np.full(10, 1.0), QUIET],
        r"clipped: 10 consecutive samples .* from 0\.000 s",
    ),
    "stereo": (np.stack([QUIET, QUIET], axis=1), "mono clip, found 2 channels"),
    "unreadable": (b"not a wave file at all", "RIFF/WAVE header"),
    "truncated": (5000, "truncated"),
}


@pytest.mark.parametrize("kind", list(DAMAGE))
def test_bad_clip_is_an_error_naming_it_or_skipped(small, kind):
    file = ROWS[1].split(",")[0]
    content, message = DAMAGE[kind]
    if isinstance(content, bytes):
        (small / file).write_bytes(content)
    elif isinstance(content, int):
        (small / file).write_bytes((small / file).read_bytes()[:content])
    else:
        _write(small, file, content)
    with pytest.raises(DatasetError, match=message) as error:
        validate(find_clips(small))
    assert str(small / file) in str(error.value) and "on_bad=skip" in str(error.value)
    clips, problems = validate(find_clips(small), on_bad="skip")
    assert len(clips) == 3 and [p.path for p in problems] == [small / file]


def test_read_clip_names_an_unreadable_or_multichannel_file(small):
    file = ROWS[1].split(",")[0]
    clip = _clip(small, file)
    (small / file).write_bytes(b"RIFF\x00\x00\x00\x00WAVEjunk")
    with pytest.raises(InvalidFile, match=f"{small / file}: expected a 'data' chunk"):
        read_clip(clip)
    _write(small, file, np.full((96000, 2), 0.01))
    with pytest.raises(InvalidFile, match="mono"):
        read_clip(clip)


def test_duration_and_full_scale_limits(small):
    file = ROWS[1].split(",")[0]
    _write(small, file, np.r_[np.full(3, 1.0), np.full(5 * 16000, 0.01)])  # 3 samples at full scale: a peak
    assert len(validate(find_clips(small), duration_s=5.0)[0]) == 4
    assert validate(find_clips(small), duration_s=6.0, on_bad="skip")[1][0].path == small / file


@pytest.mark.parametrize(
    ("row", "message"),
    [
        ("x.wav,aspirin,1/4,yaw,1", "a content in .* on line 6, found 'aspirin'"),
        ("x.wav,pill,1/4,spin,1", "an action in .* on line 6, found 'spin'"),
        ("x.wav,pill,4/4,yaw,1", r"a fill in \('1/4', '2/4', '3/4'\) for 'pill' on line 6, found '4/4'"),
        ("x.wav,pill,0,yaw,1", "a fill in .* for 'pill' on line 6, found '0'"),
        ("x.wav,empty,1/4,yaw,1", r"a fill in \('0',\) for 'empty' on line 6, found '1/4'"),
        ("x.wav,pill,1/4,yaw,first", "a trial number .* on line 6, found 'first'"),
        ("x.wav,pill,1/4,yaw", "5 comma-separated fields on line 6, found 4"),
        ("../x.wav,pill,1/4,yaw,1", "a file path inside the root on line 6"),
        (ROWS[2], r"one row per clip; line 6 repeats line 4"),
        ("copy.wav,pill,1/4,shake,1", r"line 6 repeats line 2 \(pill/1of4/shake/01\)"),
    ],
    ids=["content", "action", "fill", "fill-0", "empty-fill", "trial", "fields", "outside", "row", "clip"],
)
def test_malformed_manifest_lines_are_named(small, row, message):
    (small / MANIFEST).write_text(HEADER + "\n".join(ROWS) + "\n" + row + "\n")
    with pytest.raises(DatasetError, match=message) as error:
        find_clips(small)
    assert str(small / MANIFEST) in str(error.value)


def test_every_bad_line_is_listed_and_a_bad_or_absent_manifest_named(small, tmp_path):
    (small / MANIFEST).write_text(HEADER + ROWS[0] + "\nx.wav,aspirin,1/4,yaw,1\ny.wav,pill,1/4,spin,2\n")
    with pytest.raises(DatasetError, match="2 invalid input") as error:
        find_clips(small)
    assert "line 3" in str(error.value) and "line 4" in str(error.value)
    (small / MANIFEST).write_text("path,label\n" + ROWS[0] + "\n")
    with pytest.raises(
        DatasetError, match="the header line 'file,content,fill,action,trial', found 'path,label'"
    ):
        find_clips(small)
    (small / MANIFEST).write_bytes(b"\xff\xfe\x00bad")
    with pytest.raises(DatasetError, match="UTF-8"):
        find_clips(small)
    (small / MANIFEST).unlink()
    with pytest.raises(FileNotFoundError, match=f"{small / MANIFEST}: missing"):
        find_clips(small)
    with pytest.raises(FileNotFoundError, match="not a folder"):
        find_clips(tmp_path / "nowhere")
