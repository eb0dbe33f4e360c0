"""Bad input: missing files are skipped with a warning, invalid content is an error naming the paths.

Each test damages a private copy of the tiny root and checks the reader (`read_cy101`) and, where the
problem is only found on a full read, the feature cache build (`FeatureCache.load`).
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import pytest

from mmnet.data.cy101.behaviors import behavior
from mmnet.data.cy101.cache import FeatureCache
from mmnet.data.cy101.features import ExplorationFeatures
from mmnet.data.cy101.layout import Index, read_cy101
from mmnet.data.problems import DatasetError

HOLD = behavior("hold")
N_HOLD = 15


def rc_dir(root: Path, obj: str, folder: str = "hold") -> Path:
    return root / "rc_data" / obj / "trial_1" / "exec_1" / folder


def vision_dir(root: Path, obj: str, folder: str = "hold") -> Path:
    (found,) = root.glob(f"vision_data_part*/{obj}/trial_1/exec_1/{folder}")
    return found


def wav_of(root: Path, obj: str) -> Path:
    (wav,) = (rc_dir(root, obj) / "hearing").glob("*.wav")
    return wav


def torques_of(root: Path, obj: str) -> Path:
    return rc_dir(root, obj) / "proprioception" / "ttrq0.txt"


def first_frame(root: Path, obj: str) -> Path:
    """The first frame is always among the equally spaced frames the features use."""
    return sorted(vision_dir(root, obj).glob("*.jpg"))[0]


def middle_frame(root: Path, obj: str) -> Path:
    frames = sorted(vision_dir(root, obj).glob("*.jpg"))
    return frames[len(frames) // 2]


def rid(obj: str, folder: str = "hold") -> str:
    return f"{obj}/trial_1/exec_1/{folder}"


def cut_in_half(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def edit_line(path: Path, line: int, edit) -> None:
    """Replace 1-based line ``line`` of a tab-separated file by ``edit(fields)``."""
    lines = path.read_text().splitlines()
    lines[line - 1] = "\t".join(edit(lines[line - 1].split("\t")))
    path.write_text("\n".join(lines) + "\n")


FEW = ("ball_base", "can_arizona", "cup_isu", "cup_metal")


def few(index: Index) -> Index:
    """The index cut down to a few recordings (damaged ones among them), to keep cache builds quick."""
    return Index(
        index.root, tuple(r for r in index.recordings if r.object in FEW), index.skipped, index.invalid
    )


def load(cache_root: Path, index: Index, on_bad: str = "error"):
    cache = FeatureCache(cache_root, workers=1, progress=False)
    return cache.load("t", HOLD, ExplorationFeatures(), index, on_bad=on_bad)


def assert_no_entry(cache_root: Path) -> None:
    """No built entry (meta.json) and no leftover temporary folders anywhere under the cache root."""
    assert not list(cache_root.rglob("meta.json"))
    assert not list(cache_root.rglob("*.npy"))
    assert not [p for p in cache_root.rglob(".*")], "a temporary folder was left behind"


@pytest.fixture
def tmp_cache(tmp_path) -> Path:
    return tmp_path / "cache"


# 1. Missing files: always skipped with a warning naming them, even with on_bad="error".

MISSING = {
    "torques": lambda root: torques_of(root, "can_coke").unlink(),
    "audio": lambda root: wav_of(root, "can_coke").unlink(),
    "frames": lambda root: [p.unlink() for p in vision_dir(root, "can_coke").glob("*.jpg")],
    "vision_folder": lambda root: shutil.rmtree(vision_dir(root, "can_coke")),
    "rc_folder": lambda root: shutil.rmtree(rc_dir(root, "can_coke")),
}


@pytest.mark.parametrize("what", sorted(MISSING))
def test_missing_file_is_skipped_with_a_warning(tiny_copy, tmp_cache, caplog, what):
    expected_path = {
        "torques": str(torques_of(tiny_copy, "can_coke")),
        "audio": str(rc_dir(tiny_copy, "can_coke") / "hearing"),
        "frames": rid("can_coke"),
        "vision_folder": rid("can_coke"),
        "rc_folder": str(rc_dir(tiny_copy, "can_coke")),
    }[what]
    MISSING[what](tiny_copy)
    with caplog.at_level(logging.WARNING):
        index = read_cy101(tiny_copy, [HOLD])  # on_bad="error" by default: does not raise
    ids = [r.id for r in index.recordings]
    assert len(ids) == N_HOLD - 1
    assert rid("can_coke") not in ids
    assert rid("can_arizona") in ids and rid("cup_yellow") in ids
    assert index.skipped, "the missing recording is not listed"
    assert {p.kind for p in index.skipped} == {"missing"}
    assert {p.recording for p in index.skipped} == {rid("can_coke")}
    assert any(expected_path in str(p.path) for p in index.skipped), index.skipped
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert any(rid("can_coke") in w and expected_path in w and "missing" in w for w in warnings), warnings
    assert index.summary()["skipped"][0]["kind"] == "missing"

    features = load(tmp_cache, few(index))  # the cache builds the rest and records what was skipped
    assert sorted(features.objects) == sorted(FEW)
    assert {p["recording"] for p in features.meta["skipped"]} == {rid("can_coke")}
    assert {p["kind"] for p in features.meta["skipped"]} == {"missing"}


def test_missing_files_do_not_hide_other_recordings_of_the_object(tiny_copy):
    torques_of(tiny_copy, "can_coke").unlink()
    index = read_cy101(tiny_copy, [HOLD, behavior("tap")])
    ids = {r.id for r in index.recordings}
    assert rid("can_coke", "tap") in ids
    assert rid("can_coke", "hold") not in ids
    assert len(ids) == 2 * N_HOLD - 1


# 2a. Invalid content found by the reader's cheap checks.

READER_INVALID = {
    # name: (damage, path of the offending file, words of what was expected)
    "truncated_wav": (
        lambda root: cut_in_half(wav_of(root, "cup_isu")),
        lambda root: wav_of(root, "cup_isu"),
        "truncated",
    ),
    "garbage_wav": (
        lambda root: wav_of(root, "cup_isu").write_bytes(b"not a wave file at all " * 100),
        lambda root: wav_of(root, "cup_isu"),
        "RIFF/WAVE header",
    ),
    "empty_wav": (
        lambda root: wav_of(root, "cup_isu").write_bytes(b""),
        lambda root: wav_of(root, "cup_isu"),
        "RIFF/WAVE header",
    ),
    "truncated_jpeg": (
        lambda root: cut_in_half(middle_frame(root, "cup_isu")),
        lambda root: middle_frame(root, "cup_isu"),
        "complete JPEG",
    ),
    "torque_text": (
        lambda root: torques_of(root, "cup_isu").write_text("hello\tworld\n"),
        lambda root: torques_of(root, "cup_isu"),
        "integer nanosecond timestamp",
    ),
}


@pytest.mark.parametrize("case", sorted(READER_INVALID))
def test_invalid_file_found_by_the_reader(tiny_copy, tmp_cache, case):
    damage, offending, expected = READER_INVALID[case]
    path = offending(tiny_copy)
    damage(tiny_copy)

    with pytest.raises(DatasetError) as excinfo:
        read_cy101(tiny_copy, [HOLD])
    message = str(excinfo.value)
    assert str(path) in message
    assert expected in message
    assert "data.on_bad=skip" in message
    found = [(p.path, p.kind, p.recording) for p in excinfo.value.problems]
    assert found == [(path, "invalid", rid("cup_isu"))]

    index = read_cy101(tiny_copy, [HOLD], on_bad="skip")
    ids = [r.id for r in index.recordings]
    assert len(ids) == N_HOLD - 1 and rid("cup_isu") not in ids
    assert [(p.path, p.kind) for p in index.skipped] == [(path, "invalid")]
    assert expected in index.skipped[0].expected

    features = load(tmp_cache, few(index))  # the skipped recording never reaches the cache
    assert sorted(features.objects) == sorted(set(FEW) - {"cup_isu"})
    assert [p["path"] for p in features.meta["skipped"]] == [str(path)]


def test_object_folder_without_a_category(tiny_copy):
    part = vision_dir(tiny_copy, "ball_base").parents[3]
    (tiny_copy / "rc_data" / "ball_base").rename(tiny_copy / "rc_data" / "weird")
    (part / "ball_base").rename(part / "weird")

    with pytest.raises(DatasetError) as excinfo:
        read_cy101(tiny_copy, [HOLD])
    message = str(excinfo.value)
    assert str(tiny_copy / "rc_data" / "weird") in message
    assert "<category>_<name>" in message
    assert {(p.recording, p.kind) for p in excinfo.value.problems} == {("weird", "invalid")}

    index = read_cy101(tiny_copy, [HOLD], on_bad="skip")
    objects = {r.object for r in index.recordings}
    assert len(objects) == N_HOLD - 1
    assert "weird" not in objects and "ball_base" not in objects
    assert {p.recording for p in index.skipped} == {"weird"}
    assert tiny_copy / "rc_data" / "weird" in {p.path for p in index.skipped}


def test_object_folder_without_a_category_names_both_folders(tiny_copy):
    part = vision_dir(tiny_copy, "ball_base").parents[3]
    (tiny_copy / "rc_data" / "ball_base").rename(tiny_copy / "rc_data" / "weird")
    (part / "ball_base").rename(part / "weird")
    with pytest.raises(DatasetError) as excinfo:
        read_cy101(tiny_copy, [HOLD])
    assert str(part / "weird") in str(excinfo.value)


def test_unknown_behavior_folder(tiny_copy):
    dance = rc_dir(tiny_copy, "ball_base", "dance")
    dance.mkdir()

    with pytest.raises(DatasetError) as excinfo:
        read_cy101(tiny_copy, [HOLD])
    message = str(excinfo.value)
    assert str(dance) in message
    assert "a behavior folder" in message and "hold" in message and "lift_slow" in message
    assert [(p.path, p.recording, p.kind) for p in excinfo.value.problems] == [
        (dance, rid("ball_base", "dance"), "invalid")
    ]

    index = read_cy101(tiny_copy, [HOLD], on_bad="skip")
    assert len(index.recordings) == N_HOLD  # ball_base's hold is fine
    assert rid("ball_base") in {r.id for r in index.recordings}
    assert [p.path for p in index.skipped] == [dance]


def test_known_extra_folders_are_not_problems(tiny_copy):
    rc_dir(tiny_copy, "ball_base", "pre_tap_look").mkdir()
    rc_dir(tiny_copy, "ball_base", "post_tap_look").mkdir()
    index = read_cy101(tiny_copy, [HOLD])
    assert index.skipped == ()
    assert len(index.recordings) == N_HOLD


def test_two_invalid_files_are_named_in_one_error(tiny_copy):
    wav, frame = wav_of(tiny_copy, "ball_blue"), middle_frame(tiny_copy, "cup_yellow")
    cut_in_half(wav)
    cut_in_half(frame)
    with pytest.raises(DatasetError) as excinfo:
        read_cy101(tiny_copy, [HOLD])
    message = str(excinfo.value)
    assert str(wav) in message and str(frame) in message
    assert message.startswith("2 invalid input(s):")
    assert {p.path for p in excinfo.value.problems} == {wav, frame}

    index = read_cy101(tiny_copy, [HOLD], on_bad="skip")
    assert {p.path for p in index.skipped} == {wav, frame}
    assert len(index.recordings) == N_HOLD - 2


def test_invalid_and_missing_together(tiny_copy, caplog):
    """A missing file does not hide an invalid one; on skip both are listed with their kinds."""
    wav = wav_of(tiny_copy, "ball_blue")
    cut_in_half(wav)
    torques_of(tiny_copy, "can_coke").unlink()
    with pytest.raises(DatasetError) as excinfo:
        read_cy101(tiny_copy, [HOLD])
    assert [p.path for p in excinfo.value.problems] == [wav]  # the error lists the invalid ones only
    index = read_cy101(tiny_copy, [HOLD], on_bad="skip")
    assert {(p.recording, p.kind) for p in index.skipped} == {
        (rid("ball_blue"), "invalid"),
        (rid("can_coke"), "missing"),
    }
    assert len(index.recordings) == N_HOLD - 2


# 2b. Invalid content the cheap checks cannot see: found when the cache build reads it in full.


def drop_a_column(root: Path) -> None:
    edit_line(torques_of(root, "cup_metal"), 100, lambda fields: fields[:-1])


def torque_nan(root: Path) -> None:
    edit_line(torques_of(root, "cup_metal"), 100, lambda fields: [*fields[:3], "nan", *fields[4:]])


def zeroed_jpeg_middle(root: Path) -> None:
    """Markers intact (SOI ... EOI), the entropy-coded data zeroed in the middle: libjpeg decodes grey
    stripes and warns "premature end of data segment"."""
    path = first_frame(root, "cup_metal")
    data = bytearray(path.read_bytes())
    third = len(data) // 3
    data[third : 2 * third] = bytes(third)
    path.write_bytes(bytes(data))


def garbage_jpeg_body(root: Path) -> None:
    first_frame(root, "cup_metal").write_bytes(b"\xff\xd8" + b"garbage!" * 500 + b"\xff\xd9")


FULL_READ_INVALID = {
    "torque_columns": (drop_a_column, torques_of, "7 torques (line 100 has 7 columns)"),
    "torque_nan": (torque_nan, torques_of, "line 100 holds NaN"),
    "garbage_jpeg_body": (garbage_jpeg_body, first_frame, "a decodable JPEG image"),
    "zeroed_jpeg_middle": (zeroed_jpeg_middle, first_frame, "a decodable JPEG image (Corrupt JPEG data"),
}


@pytest.mark.parametrize("case", sorted(FULL_READ_INVALID))
def test_invalid_file_found_on_full_read(tiny_root, tiny_copy, tmp_cache, case):
    damage, offending, expected = FULL_READ_INVALID[case]
    path = offending(tiny_copy, "cup_metal")
    damage(tiny_copy)
    full = read_cy101(tiny_copy, [HOLD])  # the cheap checks pass
    assert len(full.recordings) == N_HOLD and full.skipped == ()
    index = few(full)

    with pytest.raises(DatasetError) as excinfo:
        load(tmp_cache, index)
    message = str(excinfo.value)
    assert str(path) in message
    assert expected in message
    assert "usecols" not in message  # mmnet's words only, not numpy's advice
    assert [(p.path, p.kind, p.recording) for p in excinfo.value.problems] == [
        (path, "invalid", rid("cup_metal"))
    ]
    assert_no_entry(tmp_cache)

    features = load(tmp_cache, index, on_bad="skip")
    assert sorted(features.objects) == sorted(set(FEW) - {"cup_metal"})
    assert rid("cup_metal") not in features.recording_ids
    assert set(features.arrays) == {"vision", "audio", "haptic"}
    assert all(len(a) == len(FEW) - 1 for a in features.arrays.values())
    assert [(p["path"], p["kind"]) for p in features.meta["skipped"]] == [(str(path), "invalid")]
    assert expected in features.meta["skipped"][0]["expected"]

    # fixing the file makes the skipped entry stale: it is rebuilt with every recording
    shutil.copy2(offending(tiny_root, "cup_metal"), path)
    fixed = load(tmp_cache, index)
    assert sorted(fixed.objects) == sorted(FEW)
    assert fixed.meta["skipped"] == []


def test_two_invalid_files_on_full_read_are_named_in_one_error(tiny_copy, tmp_cache):
    torque_nan(tiny_copy)
    frame = first_frame(tiny_copy, "ball_base")
    frame.write_bytes(b"\xff\xd8" + b"\x00" * 4000 + b"\xff\xd9")
    index = few(read_cy101(tiny_copy, [HOLD]))
    with pytest.raises(DatasetError) as excinfo:
        load(tmp_cache, index)
    message = str(excinfo.value)
    assert str(torques_of(tiny_copy, "cup_metal")) in message and str(frame) in message
    assert message.startswith("2 invalid input(s):")
    assert_no_entry(tmp_cache)
    features = load(tmp_cache, index, on_bad="skip")
    assert {p["recording"] for p in features.meta["skipped"]} == {rid("cup_metal"), rid("ball_base")}
    assert sorted(features.objects) == sorted(set(FEW) - {"cup_metal", "ball_base"})


def test_the_readers_and_the_full_reads_invalid_files_are_named_in_one_error(tiny_copy, tmp_cache):
    """What the training job does (`mmnet.data.cy101.prepare`): the reader defers its invalid files to
    the cache, which raises them with the ones its full read finds, so one run names them all."""
    wav = wav_of(tiny_copy, "cup_isu")
    cut_in_half(wav)
    drop_a_column(tiny_copy)
    with pytest.raises(DatasetError) as excinfo:  # the reader alone raises its own at once
        read_cy101(tiny_copy, [HOLD])
    assert [p.path for p in excinfo.value.problems] == [wav]
    index = few(read_cy101(tiny_copy, [HOLD], defer_invalid=True))
    assert [p.path for p in index.invalid] == [wav]
    assert rid("cup_isu") not in {r.id for r in index.recordings}
    with pytest.raises(DatasetError) as excinfo:
        load(tmp_cache, index)
    assert sorted(str(p.path) for p in excinfo.value.problems) == sorted(
        [str(wav), str(torques_of(tiny_copy, "cup_metal"))]
    )
    assert str(excinfo.value).startswith("2 invalid input(s):")
    assert_no_entry(tmp_cache)
    skipping = read_cy101(tiny_copy, [HOLD], on_bad="skip", defer_invalid=True)
    assert skipping.invalid == () and wav in {p.path for p in skipping.skipped}  # skip defers nothing


# 3. on_bad other than error/skip.


@pytest.mark.parametrize("on_bad", ["warn", "ignore", "", "Skip"])
def test_unknown_on_bad_raises_value_error(tiny_root, tmp_cache, on_bad):
    with pytest.raises(ValueError, match="data.on_bad must be 'error' or 'skip'") as excinfo:
        read_cy101(tiny_root, [HOLD], on_bad=on_bad)
    assert not isinstance(excinfo.value, DatasetError)
    assert repr(on_bad) in str(excinfo.value)

    index = few(read_cy101(tiny_root, [HOLD]))
    with pytest.raises(ValueError, match="data.on_bad must be 'error' or 'skip'") as excinfo:
        load(tmp_cache, index, on_bad=on_bad)
    assert not isinstance(excinfo.value, DatasetError)
    assert_no_entry(tmp_cache)


# 4. The cache after a failed build.


def test_cache_after_a_failed_build(tiny_root, tiny_copy, tmp_cache):
    path = torques_of(tiny_copy, "cup_isu")
    edit_line(path, 7, lambda fields: fields[:-2])
    index = few(read_cy101(tiny_copy, [HOLD]))
    for _ in range(2):  # failing twice leaves nothing either
        with pytest.raises(DatasetError, match=str(path)):
            load(tmp_cache, index)
        assert_no_entry(tmp_cache)

    shutil.copy2(torques_of(tiny_root, "cup_isu"), path)
    features = load(tmp_cache, index)
    assert sorted(features.objects) == sorted(FEW)
    assert features.meta["skipped"] == []
    assert all(len(a) == len(FEW) for a in features.arrays.values())
    entries = [p.parent for p in tmp_cache.rglob("meta.json")]
    assert entries == [Path(features.meta["path"])]
    assert not [p for p in tmp_cache.rglob(".*")]
    again = load(tmp_cache, index)  # and the next load is a cache hit on the same entry
    assert again.meta["build_seconds"] == features.meta["build_seconds"]
    assert again.meta["path"] == features.meta["path"]


def test_entry_built_with_skip_is_not_reused_silently_with_error(tiny_copy, tmp_cache):
    torque_nan(tiny_copy)
    index = few(read_cy101(tiny_copy, [HOLD]))
    assert len(load(tmp_cache, index, on_bad="skip").recording_ids) == len(FEW) - 1
    with pytest.raises(DatasetError, match=str(torques_of(tiny_copy, "cup_metal"))):
        load(tmp_cache, index, on_bad="error")
