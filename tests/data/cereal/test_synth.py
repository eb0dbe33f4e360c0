"""The synthetic 'making cereal' generator: layout, determinism, resume, and physics the streams agree on."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import soundfile
from scipy import signal
from scipy.spatial.transform import Rotation

from mmnet.data.cereal.layout import (
    CLASSES,
    FILES,
    GARBAGE,
    find_recordings,
    frame_labels,
    read_audio,
    read_audio_times,
    read_labels,
    read_poses,
    role_of,
    validate,
)
from mmnet.data.cereal.synth.generate import MANIFEST, CerealSettings, generate, write_recording
from mmnet.data.synth.__main__ import main as synth_main
from tests.shared import generated_once

TINY = CerealSettings(seed=0, subjects=2, recordings_per_subject=1)


def tiny_cereal_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny root (2 subjects x 1 recording), generated once per session and shared by the test modules."""
    return generated_once(
        tmp_path_factory, "cereal_tiny", lambda root: generate(root, TINY, workers=1, progress=False)
    )


@pytest.fixture(scope="session")
def cereal_root(tmp_path_factory) -> Path:
    """Do not modify."""
    return tiny_cereal_root(tmp_path_factory)


def _digest(folder: Path) -> str:
    h = hashlib.sha256()
    for path in sorted(p for p in folder.rglob("*") if p.is_file() and p.name != MANIFEST):
        h.update(str(path.relative_to(folder)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def _recordings(root: Path):
    recordings, problems = validate(find_recordings(root))
    assert problems == []
    return recordings


def test_layout_and_manifest(cereal_root):
    visible = {p.name for p in cereal_root.iterdir() if not p.name.startswith(".")}
    assert visible == {MANIFEST, "s01", "s02"}
    for folder in (cereal_root / "s01" / "r01", cereal_root / "s02" / "r01"):
        assert sorted(p.name for p in folder.iterdir()) == sorted(FILES)
        info = soundfile.info(str(folder / "audio.wav"))
        assert (info.samplerate, info.channels, info.subtype) == (16000, 4, "PCM_32")
        assert 20.0 < info.duration < 60.0
        assert (folder / "audio_timestamps.tsv").read_text().startswith("first_sample\ttime_s\n")
        assert (folder / "poses.tsv").read_text().startswith("time_s\tobject\tx\ty\tz\tqw\tqx\tqy\tqz\n")
        ass = (folder / "labels.ass").read_text()
        assert "[Script Info]" in ass and "[V4+ Styles]" in ass
        assert "Format: Layer, Start, End, Style, Name, MarginL, MarginR, MarginV, Effect, Text" in ass
    manifest = json.loads((cereal_root / MANIFEST).read_text())
    assert manifest["generator"] == "cereal"
    assert manifest["settings"] == {"seed": 0, "subjects": 2, "recordings_per_subject": 1}
    assert sorted(manifest["recordings"]) == ["s01/r01", "s02/r01"]


def test_same_seed_same_bytes_and_a_subset_equals_the_whole(cereal_root, tmp_path, capsys):
    subset = tmp_path / "subset"
    code = synth_main(
        ["cereal", "--out", str(subset), "--subjects", "1", "--recordings-per-subject", "1", "--quiet"]
    )
    assert code == 0
    assert "1 recordings written" in capsys.readouterr().out
    assert _digest(subset / "s01") == _digest(cereal_root / "s01")
    write_recording(0, 2, 1, tmp_path / "alone")
    assert _digest(tmp_path / "alone") == _digest(cereal_root / "s02" / "r01")
    write_recording(1, 2, 1, tmp_path / "other_seed")
    assert _digest(tmp_path / "other_seed") != _digest(cereal_root / "s02" / "r01")


def test_rerun_skips_complete_recordings_and_refuses_other_settings(cereal_root, tmp_path):
    root = tmp_path / "copy"
    shutil.copytree(cereal_root, root)
    assert generate(root, TINY, progress=False) == []
    before = _digest(root / "s02")
    shutil.rmtree(root / "s02")
    (root / ".partial" / "s02-r01").mkdir(parents=True)  # left by an interrupted generation
    (root / ".partial" / "s02-r01" / "audio.wav").write_bytes(b"RIFF")
    assert generate(root, TINY, workers=1, progress=False) == ["s02/r01"]
    assert _digest(root / "s02") == before
    assert not (root / ".partial").exists()
    with pytest.raises(ValueError, match="other settings"):
        generate(root, CerealSettings(seed=3, subjects=2, recordings_per_subject=1), progress=False)
    explore = tmp_path / "explore"
    explore.mkdir()
    (explore / MANIFEST).write_text(json.dumps({"generator": "explore", "behaviors": ["tap"]}))
    with pytest.raises(ValueError, match="other settings.*explore"):
        generate(explore, TINY, progress=False)
    with pytest.raises(ValueError, match=">= 1"):
        CerealSettings(subjects=0).recording_ids()


def test_audio_and_pose_clocks_are_offset_and_the_timestamps_recover_it(cereal_root):
    """The milk pour's sound lines up with the milk box's tilt on the recording clock (to a few tens of
    ms), while taking sample 0 as the first video frame is off by the generator's offset (0.05 to 0.3 s)."""
    truth = json.loads((cereal_root / MANIFEST).read_text())["recordings"]
    for rec in _recordings(cereal_root):
        samples, rate = read_audio(rec)
        times = read_audio_times(rec)
        offset = truth[rec.id]["audio_offset_s"]
        assert 0.05 <= abs(offset) <= 0.3
        assert times[0] - rec.video_span_s[0] == pytest.approx(offset, abs=2e-3)
        hop = 160
        band = signal.sosfilt(signal.butter(4, [200, 2000], "band", fs=rate, output="sos"), samples)
        envelope = np.log(np.sqrt(np.convolve(band**2, np.ones(hop) / hop, "same")[::hop]) + 1e-6)
        (pour,) = [s for s in read_labels(rec.labels, rec.video_span_s[0]) if s.label == "pour milk"]
        grid = np.arange(pour.start_s - 1.5, pour.end_s + 1.5, 0.01)
        milk = _track(rec, "milk")
        tilt = np.interp(grid, milk.times_s, _tilt_deg(milk))
        naive = rec.video_span_s[0] + np.arange(0, len(samples), hop) / rate
        assert abs(_best_lag(grid, times[::hop], envelope, tilt)) <= 0.04
        assert _best_lag(grid, naive, envelope, tilt) == pytest.approx(-offset, abs=0.04)


def _track(rec, role: str):
    (track,) = [t for name, t in read_poses(rec).items() if role_of(name) == role]
    return track


def _tilt_deg(track) -> np.ndarray:
    """Rotation from the object's first tracked orientation, degrees."""
    rotation = Rotation.from_quat(
        np.roll(track.quaternion, -1, axis=1)
    )  # (w, x, y, z) -> scipy's (x, y, z, w)
    return np.degrees((rotation[0].inv() * rotation).magnitude())


def _best_lag(grid, audio_t, envelope, tilt) -> float:
    """The audio lag (s) that best matches the sound's envelope to milk flowing past some tilt (fitted)."""
    fits = [
        (np.corrcoef(np.interp(grid + lag, audio_t, envelope), np.clip(tilt - flow_deg, 0, 20))[0, 1], lag)
        for flow_deg in range(40, 95, 5)
        if tilt.max() > flow_deg
        for lag in np.arange(-0.5, 0.501, 0.01)
    ]
    return float(max(fits)[1])


def test_pouring_looks_and_sounds_like_pouring(cereal_root):
    pour_milk, pour_cereals, garbage = (CLASSES.index(c) for c in ("pour milk", "pour cereals", GARBAGE))
    for rec in _recordings(cereal_root):
        segments = read_labels(rec.labels, rec.video_span_s[0])
        milk, cereal, cup = (_track(rec, role) for role in ("milk", "cereal", "cup"))
        assert _tilt_deg(milk)[frame_labels(segments, milk.times_s) == pour_milk].max() > 60.0
        cereal_tilt = _tilt_deg(cereal)[frame_labels(segments, cereal.times_s) == pour_cereals]
        assert cereal_tilt.max() > 60.0
        assert (
            np.ptp(cup.position_m, axis=0).max() < 0.15
        )  # the cup stays on the table (or is pushed a little)

        samples, rate = read_audio(rec)
        freqs, frame_t, spectrum = signal.stft(samples, rate, nperseg=400, noverlap=400 - 133)
        frame_t = read_audio_times(rec)[0] + frame_t
        power = np.abs(spectrum) ** 2
        low_mid = power[(freqs >= 200) & (freqs < 2000)].sum(axis=0)
        labels = frame_labels(segments, frame_t)
        assert np.median(low_mid[labels == pour_milk]) > 10 * np.median(low_mid[labels == garbage])
        high = power[(freqs >= 2000) & (freqs < 6000)].sum(axis=0)
        assert np.median(high[labels == pour_cereals]) > 10 * np.median(high[labels == garbage])
