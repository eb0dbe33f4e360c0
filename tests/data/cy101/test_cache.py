"""The feature cache: miss, hit, invalidation on changed input or settings, atomic builds."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

import mmnet.data.cy101.cache as cache_module
from mmnet.data.cy101.behaviors import behavior
from mmnet.data.cy101.cache import FeatureCache
from mmnet.data.cy101.features import ExplorationFeatures
from mmnet.data.cy101.layout import read_cy101
from tests.settings import another_value

HOLD = behavior("hold")


def _load(root, cache_dir, settings=None):
    index = read_cy101(root, [HOLD])
    return FeatureCache(cache_dir, workers=1, progress=False).load(
        "tiny", HOLD, settings or ExplorationFeatures(), index
    )


def _entries(cache_dir):
    return sorted(p for p in (cache_dir / "tiny" / "hold").iterdir())


def test_miss_builds_then_hit_reuses(tiny_root, tmp_path, monkeypatch):
    first = _load(tiny_root, tmp_path)
    assert isinstance(first.arrays["vision"], np.memmap)
    built = first.meta["path"]

    def no_rebuild(*args, **kwargs):
        raise AssertionError("a cache hit must not rebuild")

    monkeypatch.setattr(FeatureCache, "_build", no_rebuild)
    second = _load(tiny_root, tmp_path)
    assert second.meta["path"] == built
    np.testing.assert_array_equal(second.arrays["haptic"], first.arrays["haptic"])
    assert second.recording_ids == first.recording_ids


def test_changed_input_makes_the_entry_stale(tiny_copy, tmp_path):
    before = _load(tiny_copy, tmp_path)
    torque_file = (
        tiny_copy / "rc_data" / "ball_base" / "trial_1" / "exec_1" / "hold" / "proprioception" / "ttrq0.txt"
    )
    lines = torque_file.read_text().splitlines()
    stamp, *values = lines[0].split("\t")
    lines[0] = "\t".join([stamp, *[str(float(v) + 50.0) for v in values]])
    torque_file.write_text("\n".join(lines) + "\n")
    os.utime(torque_file, ns=(1, 1))
    row = before.recording_ids.index("ball_base/trial_1/exec_1/hold")
    old_first_value = float(before.arrays["haptic"][row, 0, 0])
    after = _load(tiny_copy, tmp_path)
    assert after.meta["fingerprint"] != before.meta["fingerprint"]
    assert float(after.arrays["haptic"][row, 0, 0]) > old_first_value + 40.0
    assert len(_entries(tmp_path)) == 1  # rebuilt in place, no stale copy left


def test_other_settings_get_their_own_entry(tiny_root, tmp_path):
    default = _load(tiny_root, tmp_path)
    small = _load(tiny_root, tmp_path, ExplorationFeatures(video_width=60, video_height=45, n_mels=40))
    assert default.meta["path"] != small.meta["path"]
    assert small.arrays["vision"].shape[-2:] == (45, 60)
    assert small.arrays["audio"].shape[2] == 40
    assert len(_entries(tmp_path)) == 2


def test_interrupted_build_leaves_nothing(tiny_root, tmp_path, monkeypatch):
    calls = {"n": 0}
    real = cache_module.extract

    def dies_midway(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 5:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(cache_module, "extract", dies_midway)
    with pytest.raises(KeyboardInterrupt):
        _load(tiny_root, tmp_path)
    assert _entries(tmp_path) == []
    monkeypatch.setattr(cache_module, "extract", real)
    assert len(_load(tiny_root, tmp_path)) == 15


def test_the_same_root_named_relatively_or_absolutely_hits_the_same_entry(tiny_root, tmp_path, monkeypatch):
    built = _load(tiny_root, tmp_path)
    monkeypatch.chdir(tiny_root.parent)
    monkeypatch.setattr(
        FeatureCache, "_build", lambda *a, **k: pytest.fail("relative root rebuilt the cache")
    )
    assert _load(tiny_root.name, tmp_path).meta["path"] == built.meta["path"]


@pytest.mark.parametrize("name", [f.name for f in dataclasses.fields(ExplorationFeatures)])
def test_every_feature_setting_changed_alone_gets_its_own_entry(tiny_root, tmp_path, name):
    index = read_cy101(tiny_root, [HOLD])
    cache = FeatureCache(tmp_path, workers=1, progress=False)
    base = ExplorationFeatures()
    changed = dataclasses.replace(base, **{name: another_value(getattr(base, name))})
    assert cache.entry("tiny", HOLD, changed, index) != cache.entry("tiny", HOLD, base, index)


def test_a_non_default_haptic_rate_sets_the_haptic_length(tiny_root, tmp_path):
    settings = ExplorationFeatures(haptic_rate_hz=25.0)
    features = _load(tiny_root, tmp_path, settings)
    frames = features.arrays["vision"].shape[1]
    assert (
        features.arrays["haptic"].shape[-1]
        == round(frames * 25.0 / 10.0)
        == settings.lengths(frames)["haptic"]
    )
    assert features.rates_hz["haptic"] == 25.0
    default = _load(tiny_root, tmp_path / "default")
    assert default.arrays["haptic"].shape[-1] == 2 * features.arrays["haptic"].shape[-1]
