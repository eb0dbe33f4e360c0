"""The synthetic bottles generator: layout, determinism, resume, and the physics a listener would expect."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import soundfile

from mmnet.data.bottles.layout import ACTIONS, MANIFEST, find_clips, validate
from mmnet.data.bottles.probe import main as probe_main
from mmnet.data.bottles.synth.generate import SETTINGS_FILE, BottleSettings, generate, write_clip
from mmnet.data.medicines import CONTENTS, EMPTY, FILLS_OF
from mmnet.data.synth.__main__ import main as synth_main
from tests.shared import generated_once

TINY = BottleSettings(seed=0, trials=1)
"""All 34 bottles x 4 actions, one trial each: 136 clips, about 5 s to generate."""


def tiny_bottles_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny root, generated once per session and shared by the test modules."""
    return generated_once(
        tmp_path_factory, "bottles_tiny", lambda root: generate(root, TINY, workers=2, progress=False)
    )


@pytest.fixture(scope="session")
def bottles_root(tmp_path_factory) -> Path:
    """Do not modify."""
    return tiny_bottles_root(tmp_path_factory)


def _digest(root: Path, files: list[str]) -> str:
    h = hashlib.sha256()
    for file in files:
        h.update(file.encode())
        h.update((root / file).read_bytes())
    return h.hexdigest()


def _rms_db(root: Path) -> dict[tuple[str, str, str], float]:
    """RMS level (dBFS) of each (content, fill, action) clip of a one-trial root."""
    levels = {}
    for clip in find_clips(root):
        samples, _ = soundfile.read(str(clip.path))
        levels[clip.content, clip.fill, clip.action] = 10 * np.log10(np.mean(samples**2))
    return levels


def test_layout_manifest_and_clip_format(bottles_root):
    visible = {p.name for p in bottles_root.iterdir() if not p.name.startswith(".")}
    assert visible == {MANIFEST, SETTINGS_FILE} | {c.replace(" ", "_") for c in CONTENTS}
    lines = (bottles_root / MANIFEST).read_text().splitlines()
    assert lines[0] == "file,content,fill,action,trial"
    assert lines[1] == "alcohol/1of4/yaw/01.wav,alcohol,1/4,yaw,1"
    assert "empty/0/shake/01.wav,empty,0,shake,1" in lines
    assert "red_dates/3of4/pitch/01.wav,red dates,3/4,pitch,1" in lines
    assert len(lines) == 1 + 34 * 4
    info = soundfile.info(str(bottles_root / "semen_cassiae" / "2of4" / "roll" / "01.wav"))
    assert (info.samplerate, info.channels, info.subtype, info.frames) == (16000, 1, "PCM_16", 96000)
    made = json.loads((bottles_root / SETTINGS_FILE).read_text())
    assert (made["generator"], made["settings"]["seed"], made["settings"]["trials"]) == ("bottles", 0, 1)
    clips, problems = validate(find_clips(bottles_root))
    assert problems == [] and len(clips) == 136  # nothing silent, clipped or short


def test_same_seed_same_bytes_and_a_subset_equals_the_whole(bottles_root, tmp_path, capsys):
    subset = tmp_path / "subset"
    args = [
        "bottles",
        "--out",
        str(subset),
        "--trials",
        "1",
        "--contents",
        "pill,empty",
        "--actions",
        "shake",
    ]
    assert synth_main([*args, "--actions", "shake", "--quiet", "--workers", "1"]) == 0
    assert "4 clips written" in capsys.readouterr().out
    files = ["empty/0/shake/01.wav"] + [f"pill/{f}/shake/01.wav" for f in ("1of4", "2of4", "3of4")]
    assert sorted(str(c.path.relative_to(subset)) for c in find_clips(subset)) == sorted(files)
    assert _digest(subset, files) == _digest(bottles_root, files)
    write_clip(0, "tablet", "2/4", "yaw", 1, tmp_path / "alone.wav")
    same = bottles_root / "tablet" / "2of4" / "yaw" / "01.wav"
    assert (tmp_path / "alone.wav").read_bytes() == same.read_bytes()
    write_clip(1, "tablet", "2/4", "yaw", 1, tmp_path / "other_seed.wav")
    assert (tmp_path / "other_seed.wav").read_bytes() != same.read_bytes()


def test_rerun_skips_complete_clips_and_refuses_other_settings(bottles_root, tmp_path):
    root = tmp_path / "copy"
    shutil.copytree(bottles_root, root)
    assert generate(root, TINY, progress=False) == []
    lost = root / "oyster" / "1of4" / "shake" / "01.wav"
    before = lost.read_bytes()
    lost.unlink()
    (root / ".partial").mkdir()
    (root / ".partial" / "oyster-1of4-shake-01.wav").write_bytes(b"RIFF")  # an interrupted write
    assert generate(root, TINY, workers=1, progress=False) == ["oyster/1of4/shake/01.wav"]
    assert lost.read_bytes() == before
    assert not (root / ".partial").exists()
    with pytest.raises(ValueError, match="other settings"):
        generate(root, BottleSettings(seed=3, trials=1), progress=False)
    foreign = tmp_path / "real"
    foreign.mkdir()
    (foreign / MANIFEST).write_text("file,content,fill,action,trial\n")
    with pytest.raises(ValueError, match="did not generate"):
        generate(foreign, TINY, progress=False)
    with pytest.raises(ValueError, match=">= 1"):
        BottleSettings(trials=0).clips()
    with pytest.raises(ValueError, match="subset of"):
        BottleSettings(contents=("aspirin",)).clips()
    assert synth_main(["bottles", "--out", str(tmp_path / "x"), "--actions", "spin", "--quiet"]) == 2


def test_fuller_bottles_are_quieter_empty_is_quietest_and_shaking_is_loudest(bottles_root):
    """Under shake, a 1/4-full bottle is louder than a 3/4-full one of the same content (more room for the
    contents to move, less damping), the empty bottle quieter than any content; shaking is louder than
    turning the bottle about its axis (yaw) for every content, since it throws the contents about."""
    db = _rms_db(bottles_root)
    filled = [c for c in CONTENTS if c != EMPTY]
    fuller = [db[c, "1/4", "shake"] - db[c, "3/4", "shake"] for c in filled]
    assert np.mean(fuller) > 2.0 and sum(d > 0 for d in fuller) >= 9
    empty = db[EMPTY, "0", "shake"]
    assert all(empty < np.mean([db[c, f, "shake"] for f in FILLS_OF[c]]) for c in filled)
    louder = [np.mean([db[c, f, "shake"] - db[c, f, "yaw"] for f in FILLS_OF[c]]) for c in filled]
    assert min(louder) > 0.0 and np.mean(louder) > 6.0
    assert set(ACTIONS) == {a for _, _, a in db}


def test_probe_tells_liquid_from_nothing_when_shaken(tmp_path, capsys):
    root = tmp_path / "probe"
    settings = BottleSettings(trials=6, contents=("alcohol", "empty"), actions=("shake",))
    generate(root, settings, workers=1, progress=False)
    assert probe_main([str(root)]) == 0
    rows = {line.split(" | ")[0].strip("| "): line for line in capsys.readouterr().out.splitlines()[2:]}
    assert set(rows) == {"shake"}  # "all four" needs every action
    content, content_fill = (float(v) for v in rows["shake"].strip("| ").split(" | ")[1:])
    assert content > 90.0 and content_fill > 100 / 4
    assert probe_main([str(tmp_path / "nowhere")]) == 2
