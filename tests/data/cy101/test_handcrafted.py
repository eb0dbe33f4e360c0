"""The SVM baseline's hand-crafted features: definitions, sizes, sanity, and their cache."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from mmnet.data.cy101.behaviors import behavior
from mmnet.data.cy101.cache import FeatureCache
from mmnet.data.cy101.features import ExplorationFeatures
from mmnet.data.cy101.handcrafted import (
    CACHED_SETTINGS,
    DESCRIPTOR_SIZE,
    HandcraftedCache,
    HandcraftedFeatures,
    audio_vector,
    bag_of_words,
    bin_edges,
    energy_grid,
    flow_histograms,
    flow_vector,
    haptic_vector,
    sift_descriptors,
    time_bins,
)
from mmnet.data.cy101.layout import read_cy101

SETTINGS = HandcraftedFeatures()


def _texture(height=90, width=120, seed=0) -> np.ndarray:
    """A smooth random grey texture, ``[H, W]`` uint8."""
    noise = np.random.default_rng(seed).uniform(0, 255, (height, width)).astype(np.float32)
    return cv2.normalize(cv2.GaussianBlur(noise, (0, 0), 2.0), None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def _video(images: list[np.ndarray]) -> np.ndarray:
    """Grey images -> ``[T, 3, H, W]`` uint8 RGB, as the feature cache holds video."""
    return np.stack([np.repeat(g[None], 3, axis=0) for g in images])


@pytest.fixture(scope="module")
def tiny_features(tiny_root, tmp_path_factory):
    index = read_cy101(tiny_root, [behavior("hold")])
    cache = FeatureCache(tmp_path_factory.mktemp("cache"), workers=1, progress=False)
    return cache.load("tiny", behavior("hold"), ExplorationFeatures(), index)


def test_bin_edges_split_every_length_into_non_empty_runs():
    assert bin_edges(10, 10).tolist() == list(range(11))
    assert bin_edges(305, 10).tolist() == [0, 30, 61, 91, 122, 152, 183, 213, 244, 274, 305]
    for n in range(10, 80):
        assert (np.diff(bin_edges(n, 10)) >= 1).all()
    with pytest.raises(ValueError, match="cannot pool 9 steps into 10 bins"):
        bin_edges(9, 10)


def test_the_audio_grid_sums_the_spectrogram_energy():
    log_mel = np.random.default_rng(0).uniform(-80, 0, (60, 305)).astype(np.float32)
    grid = energy_grid(log_mel, 10, 10)
    power = 10.0 ** (log_mel.astype(np.float64) / 10.0)
    assert grid.shape == (10, 10)
    np.testing.assert_allclose(grid.sum(), power.sum(), rtol=1e-9)
    np.testing.assert_allclose(grid[0, 0], power[:6, :30].sum(), rtol=1e-9)  # bands 0-5, frames 0-29
    np.testing.assert_allclose(grid.sum(axis=1), [power[6 * i : 6 * i + 6].sum() for i in range(10)])
    vector = audio_vector(log_mel, SETTINGS)
    assert vector.shape == (100,) and vector.dtype == np.float32
    np.testing.assert_allclose(vector, 10 * np.log10(grid).ravel(), rtol=1e-5)


def test_a_louder_cell_of_the_spectrogram_raises_only_its_grid_cell():
    quiet = np.full((60, 100), -60.0)
    loud = quiet.copy()
    loud[55, 95] = 0.0  # the last band group, the last time bin
    difference = audio_vector(loud, SETTINGS) - audio_vector(quiet, SETTINGS)
    assert difference.argmax() == 99 and np.count_nonzero(np.abs(difference) > 1e-4) == 1


def test_haptic_bins_are_each_joints_mean_over_equal_time_runs():
    torques = np.stack([np.arange(60.0) + 100 * j for j in range(7)])
    binned = time_bins(torques, 10)
    assert binned.shape == (7, 10)
    np.testing.assert_allclose(binned[0], np.arange(10) * 6 + 2.5)
    np.testing.assert_allclose(binned[3], binned[0] + 300)
    vector = haptic_vector(torques.astype(np.float32), SETTINGS)
    assert vector.shape == (70,) and vector.dtype == np.float32
    np.testing.assert_allclose(vector[:10], binned[0])  # joint-major


def test_a_static_video_has_no_flow_and_a_moving_one_flows_its_way():
    still = _texture()
    static = flow_histograms(_video([still] * 5), SETTINGS)
    assert static.shape == (4, 8) and static.dtype == np.float32
    assert np.abs(static).max() < 1e-3
    # right 2 px and down 1 px a frame: flow angle atan2(1, 2) = 27 degrees, the first of 8 direction bins
    big = _texture(120, 150)
    frames = [big[15 - t : 105 - t, 15 - 2 * t : 135 - 2 * t] for t in range(4)]
    moving = flow_histograms(_video(frames), SETTINGS)
    assert moving.shape == (3, 8)
    assert (moving.argmax(axis=1) == 0).all()
    assert moving[:, 0].mean() > 5 * moving[:, 1:].sum(axis=1).mean()
    assert 1.0 < moving.sum(axis=1).mean() < 2.6  # about sqrt(5) = 2.2 pixels per frame per pixel


def test_sift_descriptors_per_frame_are_capped_and_uint8():
    video = _video([_texture(seed=s) for s in range(3)] + [np.full((90, 120), 128, np.uint8)])
    descriptors = sift_descriptors(video, 20)
    assert len(descriptors) == 4
    assert all(d.dtype == np.uint8 and d.shape[1] == DESCRIPTOR_SIZE for d in descriptors)
    assert all(0 < len(d) <= 20 for d in descriptors[:3])
    assert len(descriptors[3]) == 0  # a flat frame has no keypoint


def test_bag_of_words_and_flow_vectors():
    counts = np.zeros((2, 5, 4), np.int32)
    counts[0, :, 1] = 2
    counts[0, 0, 3] = 10
    bow = bag_of_words(counts)
    assert bow.shape == (2, 4)
    np.testing.assert_allclose(bow[0], [0, 0.5, 0, 0.5])
    np.testing.assert_array_equal(bow[1], np.zeros(4))  # no keypoint at all
    np.testing.assert_allclose(bag_of_words(counts, hellinger=True)[0], np.sqrt([0, 0.5, 0, 0.5]))
    pairs = np.arange(2 * 4 * 8, dtype=np.float32).reshape(2, 4, 8)
    one = HandcraftedFeatures(flow_time_bins=1)
    np.testing.assert_allclose(flow_vector(pairs, one), pairs.mean(axis=1))
    two = HandcraftedFeatures(flow_time_bins=2)
    halves = np.concatenate([pairs[0, :2].mean(0), pairs[0, 2:].mean(0)])
    np.testing.assert_allclose(flow_vector(pairs, two)[0], halves)
    np.testing.assert_allclose(flow_vector(pairs, SETTINGS), pairs.reshape(2, 32))  # 10 bins, 4 pairs: 4
    assert flow_vector(np.zeros((2, 0, 8)), SETTINGS).shape == (2, 8)
    assert flow_vector(np.zeros((0, 11, 8)), SETTINGS).shape == (0, 80)  # no rows
    assert SETTINGS.sizes(61) == {"vision": 280, "audio": 100, "haptic": 70}
    assert SETTINGS.sizes(2)["vision"] == 208  # look: 2 frames, 1 pair


def test_the_vision_parts_are_cached_beside_the_features_and_reused(tiny_features, monkeypatch):
    settings = HandcraftedFeatures(sift_keypoints=10)
    parts = HandcraftedCache(workers=1, progress=False).load(tiny_features, settings)
    n, t = tiny_features.arrays["vision"].shape[:2]
    assert parts.counts.shape == (n, t) and parts.flow.shape == (n, t - 1, 8)
    assert parts.descriptors.shape == (parts.counts.sum(), DESCRIPTOR_SIZE)
    assert parts.counts.max() <= 10 and parts.counts.min() > 0
    assert parts.offsets[-1, -1] == len(parts.descriptors)
    descriptors, counts = parts.row_descriptors(np.array([2]))
    expected = sift_descriptors(np.asarray(tiny_features.arrays["vision"][2]), 10)
    np.testing.assert_array_equal(descriptors, np.concatenate(expected))
    np.testing.assert_array_equal(counts[0], [len(d) for d in expected])
    entry = HandcraftedCache.entry(tiny_features, settings)
    assert entry.parent.parent == HandcraftedCache.entry(tiny_features, SETTINGS).parent.parent
    assert entry.parent.name == "handcrafted" and entry != HandcraftedCache.entry(tiny_features, SETTINGS)
    assert not [p for p in entry.parent.iterdir() if p.name.startswith(".")]  # no temporary folder left

    def no_rebuild(*args, **kwargs):
        raise AssertionError("a cache hit must not rebuild")

    monkeypatch.setattr(HandcraftedCache, "_build", no_rebuild)
    again = HandcraftedCache(workers=1, progress=False).load(tiny_features, settings)
    np.testing.assert_array_equal(again.flow, parts.flow)
    # an entry made from other features (the data changed: another fingerprint) is stale
    meta = json.loads((entry / "meta.json").read_text())
    (entry / "meta.json").write_text(json.dumps(meta | {"fingerprint": "another"}))
    with pytest.raises(AssertionError, match="must not rebuild"):
        HandcraftedCache(workers=1, progress=False).load(tiny_features, settings)


def test_only_the_per_frame_settings_key_the_cache():
    key = SETTINGS.vision_key()
    assert set(key) == set(CACHED_SETTINGS)
    assert HandcraftedFeatures(words=10, flow_time_bins=3, audio_time_bins=5).vision_key() == key
    assert HandcraftedFeatures(sift_keypoints=10).vision_key() != key
