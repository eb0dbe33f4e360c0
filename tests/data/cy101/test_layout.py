"""The CY101 reader (`mmnet.data.cy101.layout`) on the generated tiny root."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import soundfile

from mmnet.data.cy101.behaviors import behavior
from mmnet.data.cy101.layout import (
    N_JOINTS,
    category_of,
    find_recordings,
    read_audio,
    read_cy101,
    read_frame,
    read_torques,
)

HOLD = behavior("hold")
ID_PATTERN = re.compile(r"^[a-z]+_[a-z0-9_]+/trial_1/exec_1/hold$")


def object_names(root: Path) -> list[str]:
    """The object folders under rc_data, without no_object."""
    return sorted(p.name for p in (root / "rc_data").iterdir() if p.is_dir() and p.name != "no_object")


def vision_dir(root: Path, obj: str, folder: str) -> Path:
    (found,) = root.glob(f"vision_data_part*/{obj}/trial_1/exec_1/{folder}")
    return found


def copy_object(root: Path, source: str, target: str) -> None:
    """Copy an object's folders (rc_data and its vision part) under a new object name."""
    shutil.copytree(root / "rc_data" / source, root / "rc_data" / target)
    (part,) = (p for p in root.glob("vision_data_part*") if (p / source).is_dir())
    shutil.copytree(part / source, part / target)


def test_hold_recordings(tiny_root):
    index = read_cy101(tiny_root, [HOLD])
    objects = object_names(tiny_root)
    assert len(objects) == 15
    assert index.skipped == ()
    assert len(index.recordings) == 15
    assert [r.object for r in index.recordings] == objects
    assert "no_object" not in {r.object for r in index.recordings}
    for r in index.recordings:
        assert r.category == r.object.split("_")[0]
        assert r.category in {"ball", "can", "cup"}
        assert (r.behavior, r.folder, r.trial, r.execution) == ("hold", "hold", 1, 1)
        assert r.id == f"{r.object}/trial_1/exec_1/hold"
        assert ID_PATTERN.match(r.id), r.id
        # frames: 12 +- 2, sorted, all in this recording's vision folder
        assert 10 <= len(r.frames) <= 14
        assert list(r.frames) == sorted(r.frames)
        assert all(f.suffix == ".jpg" for f in r.frames)
        assert {f.parent for f in r.frames} == {vision_dir(tiny_root, r.object, "hold")}
        # audio and haptic paths on the rc_data side
        rc = tiny_root / "rc_data" / r.object / "trial_1" / "exec_1" / "hold"
        assert r.audio.parent == rc / "hearing"
        assert r.audio.suffix == ".wav"
        assert r.torques == rc / "proprioception" / "ttrq0.txt"
        assert r.positions == rc / "proprioception" / "cpos0.txt"
        # rates and durations
        assert r.audio_rate_hz == soundfile.info(str(r.audio)).samplerate == 44100
        assert r.haptic_rate_hz == pytest.approx(500.0, rel=0.01)
        assert r.video_duration_s == pytest.approx(len(r.frames) / 10.0)
        assert r.haptic_duration_s == pytest.approx(r.video_duration_s, abs=0.05)
        # the microphone starts a little before the camera and stops a little after
        assert r.video_duration_s <= r.audio_duration_s <= r.video_duration_s + 0.5
    summary = index.summary()
    assert summary["recordings"] == 15
    assert summary["objects"] == 15
    assert summary["categories"] == 3
    assert summary["by_behavior"] == {"hold": 15}
    assert summary["skipped"] == []


def test_several_behaviors_at_once(tiny_root):
    index = read_cy101(tiny_root, [behavior("hold"), behavior("tap"), behavior("look")])
    assert index.summary()["by_behavior"] == {"hold": 15, "tap": 15, "look": 15}
    assert index.skipped == ()
    tap = [r for r in index.recordings if r.behavior == "tap"]
    assert all(22 <= len(r.frames) <= 26 for r in tap)
    assert all(r.id.endswith("/tap") for r in tap)


def test_audio_rate_is_read_from_the_file(tiny_copy):
    """The sample rate comes from the wav header, not from a constant."""
    index = read_cy101(tiny_copy, [HOLD])
    target = index.recordings[3]
    samples, rate = soundfile.read(str(target.audio), always_2d=True)
    soundfile.write(str(target.audio), samples[::2], 22050, subtype="PCM_16")
    again = {r.id: r for r in read_cy101(tiny_copy, [HOLD]).recordings}
    assert again[target.id].audio_rate_hz == 22050
    assert again[target.id].audio_duration_s == pytest.approx(target.audio_duration_s, abs=1e-3)
    assert read_audio(target.audio)[1] == 22050
    assert all(r.audio_rate_hz == 44100 for i, r in again.items() if i != target.id)


def test_look_has_vision_only(tiny_root):
    index = read_cy101(tiny_root, [behavior("look")])
    assert index.skipped == ()
    assert len(index.recordings) == 15
    for r in index.recordings:
        assert r.behavior == "look"
        assert r.id == f"{r.object}/trial_1/exec_1/look"
        assert len(r.frames) == 2
        assert r.audio is None and r.torques is None and r.positions is None
        assert r.audio_rate_hz is None and r.haptic_rate_hz is None
        assert r.audio_duration_s is None and r.haptic_duration_s is None


def test_behavior_names_match_whole_path_components(tiny_copy):
    """``poke`` is a substring of the object ``tin_pokemon``: asking for poke must not pick it up."""
    assert category_of("tin_pokemon") == "tin"
    copy_object(tiny_copy, "ball_base", "tin_pokemon")  # hold, tap, look; no poke folder
    # one real poke recording, made from ball_blue's hold
    shutil.copytree(
        tiny_copy / "rc_data" / "ball_blue" / "trial_1" / "exec_1" / "hold",
        tiny_copy / "rc_data" / "ball_blue" / "trial_1" / "exec_1" / "poke",
    )
    hold_frames = vision_dir(tiny_copy, "ball_blue", "hold")
    shutil.copytree(hold_frames, hold_frames.parent / "poke")

    poke = read_cy101(tiny_copy, [behavior("poke")])
    assert [r.id for r in poke.recordings] == ["ball_blue/trial_1/exec_1/poke"]
    assert poke.skipped == ()
    assert all("tin_pokemon" not in str(p) for r in poke.recordings for p in r.frames)
    recordings, problems = find_recordings(tiny_copy, [behavior("poke")])
    assert [r.object for r in recordings] == ["ball_blue"]
    assert problems == []

    hold = {r.id: r for r in read_cy101(tiny_copy, [HOLD]).recordings}
    assert len(hold) == 16
    tin = hold["tin_pokemon/trial_1/exec_1/hold"]
    assert (tin.object, tin.category, tin.behavior) == ("tin_pokemon", "tin", "hold")
    assert {f.parent for f in tin.frames} == {vision_dir(tiny_copy, "tin_pokemon", "hold")}
    tin_rc = tiny_copy / "rc_data" / "tin_pokemon" / "trial_1" / "exec_1" / "hold"
    assert tin.audio.parent == tin_rc / "hearing"
    assert len(tin.frames) == len(hold["ball_base/trial_1/exec_1/hold"].frames)


def test_objects_spread_over_vision_parts_are_all_found(tiny_copy):
    index = read_cy101(tiny_copy, [HOLD])
    parts = {r.frames[0].parents[4].name for r in index.recordings}
    assert len(parts) > 1
    assert parts <= {f"vision_data_part{i}" for i in range(1, 5)}
    assert sorted(r.object for r in index.recordings) == object_names(tiny_copy)

    # move one object's frames to another part folder (creating part 5): still found, from there
    (moved_from,) = (p for p in tiny_copy.glob("vision_data_part*") if (p / "can_coke").is_dir())
    other = tiny_copy / "vision_data_part5"
    other.mkdir()
    shutil.move(str(moved_from / "can_coke"), str(other / "can_coke"))
    again = {r.object: r for r in read_cy101(tiny_copy, [HOLD]).recordings}
    assert len(again) == 15
    assert {f.parents[4] for f in again["can_coke"].frames} == {other}


@pytest.mark.parametrize("make", ["empty", "absent", "only_other_folders"])
def test_not_a_cy101_root(tmp_path, make):
    root = tmp_path / "nothing_here"
    if make != "absent":
        root.mkdir()
    if make == "only_other_folders":
        (root / "vision_data").mkdir()  # not a vision_data_part<k> folder
        (root / "rc").mkdir()
    with pytest.raises(FileNotFoundError, match=re.escape(str(root))) as excinfo:
        read_cy101(root, [HOLD])
    assert "rc_data" in str(excinfo.value)
    assert "vision_data_part" in str(excinfo.value)


def test_stream_readers_on_good_files(tiny_root):
    r = read_cy101(tiny_root, [HOLD]).recordings[0]

    t_s, torques = read_torques(r.torques)
    lines = r.torques.read_text().splitlines()
    assert torques.shape == (len(lines), N_JOINTS)
    assert torques.dtype == np.float32
    assert t_s[0] == 0.0
    assert np.all(np.diff(t_s) >= 0)
    first, last = int(lines[0].split("\t")[0]), int(lines[-1].split("\t")[0])
    assert t_s[-1] == pytest.approx((last - first) / 1e9, abs=1e-6)
    np.testing.assert_allclose(torques[0], [float(v) for v in lines[0].split("\t")[1:]], rtol=1e-6)

    samples, rate = read_audio(r.audio)
    stereo, _ = soundfile.read(str(r.audio), dtype="float32", always_2d=True)
    assert stereo.shape[1] == 2
    assert rate == 44100.0
    assert samples.dtype == np.float32
    np.testing.assert_array_equal(samples, stereo[:, 0])
    assert not np.array_equal(samples, stereo[:, 1])

    image = read_frame(r.frames[0])
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    np.testing.assert_array_equal(image, cv2.imread(str(r.frames[0]))[:, :, ::-1])
