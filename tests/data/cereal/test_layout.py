"""The 'making cereal' reader (`mmnet.data.cereal.layout`): round trip, labels by hand, bad input."""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import numpy as np
import pytest

from mmnet.data.cereal.labels import parse_ass
from mmnet.data.cereal.layout import (
    ACTION_PAIR,
    CLASSES,
    GARBAGE,
    ROLES,
    SUB_ACTIONS,
    InvalidFile,
    Segment,
    find_recordings,
    frame_labels,
    read_audio,
    read_audio_times,
    read_labels,
    read_poses,
    role_of,
    validate,
)
from mmnet.data.problems import DatasetError

from .test_synth import tiny_cereal_root

G = CLASSES.index(GARBAGE)


@pytest.fixture(scope="session")
def cereal_root(tmp_path_factory) -> Path:
    """Do not modify."""
    return tiny_cereal_root(tmp_path_factory)


@pytest.fixture
def cereal_copy(cereal_root, tmp_path) -> Path:
    """A private copy, for tests that damage files."""
    shutil.copytree(cereal_root, tmp_path / "root")
    return tmp_path / "root"


def test_constants():
    assert CLASSES == SUB_ACTIONS + ("garbage",) and len(CLASSES) == 7
    assert ACTION_PAIR["pour milk"] == ACTION_PAIR["close milk box"] == ("cup", "milk")
    assert ACTION_PAIR["pour cereals"] == ACTION_PAIR["open cereal box"] == ("cereal", "cup")
    assert set(ACTION_PAIR) == set(SUB_ACTIONS)
    assert all(pair == tuple(sorted(pair)) and set(pair) <= set(ROLES) for pair in ACTION_PAIR.values())
    assert (role_of("milk_2"), role_of("cup_10"), role_of("bowl_1"), role_of("milk")) == (
        "milk",
        "cup",
        None,
        None,
    )


def test_round_trip(cereal_root):
    recordings, problems = validate(find_recordings(cereal_root))
    assert problems == []
    assert [r.id for r in recordings] == ["s01/r01", "s02/r01"]
    for rec in recordings:
        assert (rec.subject, rec.sample_rate_hz, rec.channels) == (rec.id[:3], 16000.0, 4)
        assert sorted(role_of(name) for name in rec.objects) == list(ROLES)
        samples, rate = read_audio(rec)
        assert samples.dtype == np.float32 and samples.shape == (rec.n_samples,) and rate == 16000.0
        assert 0.0 < np.abs(samples).max() <= 1.0
        assert not np.array_equal(samples, read_audio(rec, channel=3)[0])  # four capsules, four signals
        times = read_audio_times(rec)
        assert times.dtype == np.float64 and times.shape == samples.shape
        assert np.all(np.diff(times) > 0)
        assert np.median(np.diff(times)) == pytest.approx(1 / 16000, rel=1e-3)
        assert (times[0], times[-1] + 1 / 16000) == pytest.approx(rec.audio_span_s, abs=1e-4)

        poses = read_poses(rec)
        assert sorted(poses) == list(rec.objects)
        for track in poses.values():
            frames = len(track.times_s)
            assert track.position_m.shape == (frames, 3) and track.quaternion.shape == (frames, 4)
            assert np.median(np.diff(track.times_s)) == pytest.approx(1 / 30, rel=0.05)
            assert np.allclose(np.linalg.norm(track.quaternion, axis=1), 1.0, atol=1e-4)
            assert 0.3 < np.linalg.norm(track.position_m, axis=1).mean() < 2.0  # metres from the Kinect
        assert min(t.times_s[0] for t in poses.values()) == rec.video_span_s[0]
        assert abs(rec.audio_span_s[0] - rec.video_span_s[0]) < 0.5  # the clocks differ by a little
        assert rec.duration_s > 15.0

        segments = read_labels(rec.labels, rec.video_span_s[0])
        assert {s.label for s in segments} >= {
            "open milk box",
            "pour milk",
            "open cereal box",
            "pour cereals",
        }
        assert [s.start_s for s in segments] == sorted(s.start_s for s in segments)
        assert all(rec.video_span_s[0] <= s.start_s < s.end_s <= rec.video_span_s[1] + 1 for s in segments)
        assert read_labels(rec.labels) == segments  # the first frame's time read from poses.tsv
        assert rec.paths == (rec.audio, rec.audio_times, rec.poses, rec.labels)
        relative = read_labels(rec.labels, 0.0)
        assert relative[0].start_s == pytest.approx(segments[0].start_s - rec.video_span_s[0], abs=1e-6)
        labels = frame_labels(segments, times[::160])
        assert {CLASSES.index("pour milk"), CLASSES.index("pour cereals"), G} <= set(labels.tolist())


def test_frame_labels_by_hand():
    segments = [
        Segment(1.0, 3.0, "pour milk"),
        Segment(2.5, 4.0, "open cereal box"),  # starts while the pour winds down: it wins
        Segment(5.0, 6.0, "close milk box"),
        Segment(5.0, 5.5, "close cereal box"),  # same start, later in the list: it wins where both are
    ]
    times = np.array([0.0, 1.0, 2.0, 2.5, 2.99, 3.0, 4.0, 5.0, 5.4, 5.5, 5.99, 6.0])
    pm, ob, cm, cb = (
        CLASSES.index(c) for c in ("pour milk", "open cereal box", "close milk box", "close cereal box")
    )
    expected = [G, pm, pm, ob, ob, ob, G, cb, cb, cm, cm, G]
    assert frame_labels(segments, times).tolist() == expected
    assert frame_labels(list(reversed(segments[:2])), times[:6]).tolist() == expected[:6]
    assert frame_labels([], times).tolist() == [G] * len(times)
    with pytest.raises(ValueError, match="unknown label"):
        frame_labels([Segment(0.0, 1.0, "stir")], times)


ASS = """\ufeff[Script Info]
Title: by hand
ScriptType: v4.00+

[V4+ Styles]
Format: Name, Fontname, Fontsize
Style: Default,Arial,20

[Events]
; the columns in another order than usual
Format: Start, Layer, Effect, Style, End, Name, Text
Comment: 0:00:00.00,0,,Default,0:00:01.00,,not a label
Dialogue: 0:00:01.50,0,,Default,0:00:04.25,,{\\i1}Pour  MILK{\\i0}
Dialogue: 0:01:02.05,0,,Default,1:00:03.00,someone,Open\\Ncereal box
Dialogue: 0:00:07.00,0,,Default,0:00:08.00,,pour milk, then stop, ok
"""


def test_ass_parsing_finds_columns_by_name_and_keeps_commas_in_text(tmp_path):
    path = tmp_path / "labels.ass"
    path.write_text(ASS, encoding="utf-8")
    events = parse_ass(path)
    assert [(line, start, end) for line, start, end, _ in events] == [
        (13, 1.5, 4.25),
        (14, 62.05, 3603.0),
        (15, 7.0, 8.0),
    ]
    assert events[2][3] == "pour milk, then stop, ok"
    with pytest.raises(InvalidFile, match=r"labels\.ass.*sub-action text.*line 15.*then stop"):
        read_labels(path, 0.0)
    path.write_text(ASS.rsplit("Dialogue", 1)[0])
    segments = read_labels(path, 100.0)
    assert [s.label for s in segments] == ["pour milk", "open cereal box"]
    assert [t for s in segments for t in (s.start_s, s.end_s)] == pytest.approx(
        [101.5, 104.25, 162.05, 3703.0]
    )


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[Script Info]\nTitle: x\n", r"an \[Events\] section"),
        ("[Events]\nDialogue: 0,0:00:01.00,0:00:02.00,Default,,0,0,0,,Pour Milk\n", r"Format line.*line 2"),
        ("[Events]\nFormat: Layer, Start, End, Text, Style\n", r"Text \(last\) on line 2"),
        (
            "[Events]\nFormat: Start, End, Text\nDialogue: 0:00:01.00,Pour Milk\n",
            r"3 comma-separated fields on line 3",
        ),
        (
            "[Events]\nFormat: Start, End, Text\nDialogue: 1.5,0:00:02.00,Pour Milk\n",
            r"H:MM:SS\.cc on line 3",
        ),
        (
            "[Events]\nFormat: Start, End, Text\nDialogue: 0:00:03.00,0:00:02.00,Pour Milk\n",
            r"End after Start on line 3",
        ),
    ],
)
def test_bad_ass(tmp_path, text, match):
    path = tmp_path / "labels.ass"
    path.write_text(text)
    with pytest.raises(InvalidFile, match=match) as error:
        read_labels(path, 0.0)
    assert str(path) in str(error.value)


def test_find_recordings_needs_a_cereal_root(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a folder"):
        find_recordings(tmp_path / "nowhere")
    (tmp_path / "s01" / "r01").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="no recordings; expected <root>/<subject>/<recording>/"):
        find_recordings(tmp_path)


def test_missing_file_is_skipped_with_a_warning(cereal_copy, caplog):
    (cereal_copy / "s01" / "r01" / "labels.ass").unlink()
    with caplog.at_level(logging.WARNING):
        recordings, skipped = validate(find_recordings(cereal_copy))
    assert [r.id for r in recordings] == ["s02/r01"]
    assert [(p.recording, p.kind, p.path.name) for p in skipped] == [("s01/r01", "missing", "labels.ass")]
    assert "s01/r01" in caplog.text and "labels.ass" in caplog.text


def _replace_line(path: Path, line: int, change) -> None:
    lines = path.read_text().splitlines()
    lines[line - 1] = change(lines[line - 1])
    path.write_text("\n".join(lines) + "\n")


def _set_field(index: int, value: str):
    return lambda line: "\t".join(value if i == index else f for i, f in enumerate(line.split("\t")))


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


DAMAGE = {
    "truncated wav": ("audio.wav", _truncate, r"audio\.wav.*truncated"),
    "pose columns": (
        "poses.tsv",
        lambda p: _replace_line(p, 5, lambda s: s.rsplit("\t", 1)[0]),
        r"9 tab.*line 5, found 8",
    ),
    "pose NaN": (
        "poses.tsv",
        lambda p: _replace_line(p, 7, _set_field(3, "nan")),
        r"finite number in column y on line 7",
    ),
    "pose quaternion": (
        "poses.tsv",
        lambda p: _replace_line(p, 9, _set_field(5, "5.0")),
        r"unit quaternion.*line 9",
    ),
    "pose object": (
        "poses.tsv",
        lambda p: p.write_text(p.read_text().replace("\tcup_", "\tbowl_")),
        r"role in.*'bowl_\d'",
    ),
    "pose header": (
        "poses.tsv",
        lambda p: _replace_line(p, 1, lambda s: s.replace("qw", "w")),
        r"header line",
    ),
    "block order": (
        "audio_timestamps.tsv",
        lambda p: _replace_line(p, 4, _set_field(1, "0.0")),
        r"time_s increasing on line 4",
    ),
    "block index": (
        "audio_timestamps.tsv",
        lambda p: _replace_line(p, 3, _set_field(0, "x")),
        r"number in column first_sample on line 3",
    ),
    "unknown label": (
        "labels.ass",
        lambda p: p.write_text(p.read_text().replace("Pour Milk", "Stir Milk")),
        r"sub-action text.*Stir Milk",
    ),
    "end before start": (
        "labels.ass",
        lambda p: p.write_text(p.read_text().replace(",0:00:", ",9:00:", 1)),
        r"End after Start on line \d+",
    ),
}


@pytest.mark.parametrize("case", sorted(DAMAGE))
def test_invalid_file_is_an_error_naming_it_or_skipped(cereal_copy, case):
    name, damage, match = DAMAGE[case]
    path = cereal_copy / "s02" / "r01" / name
    damage(path)
    with pytest.raises(DatasetError, match=match) as error:
        validate(find_recordings(cereal_copy))
    assert str(path) in str(error.value)
    recordings, skipped = validate(find_recordings(cereal_copy), on_bad="skip")
    assert [r.id for r in recordings] == ["s01/r01"]
    assert [(p.recording, p.kind, p.path) for p in skipped] == [("s02/r01", "invalid", path)]


def test_full_readers_name_the_file(cereal_copy):
    (rec,) = [r for r in validate(find_recordings(cereal_copy))[0] if r.id == "s01/r01"]
    _replace_line(rec.poses, 4, _set_field(7, "oops"))
    with pytest.raises(InvalidFile, match=r"poses\.tsv: expected a number in column qy on line 4"):
        read_poses(rec)
    with pytest.raises(InvalidFile, match="channel 4"):
        read_audio(rec, channel=4)
    rec.audio.write_bytes(b"not a wave")
    with pytest.raises(InvalidFile, match=r"audio\.wav.*readable WAVE"):
        read_audio(rec)
