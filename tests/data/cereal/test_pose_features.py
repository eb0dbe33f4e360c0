"""Pose-pair features against scipy's rotations; interpolation and alignment of the streams."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from mmnet.data.cereal.pose_features import (
    FEATURE_SETS,
    align,
    common_interval,
    euler_xyz,
    interpolate_poses,
    pair_features,
    pose_pair_matrix,
)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


def random_rotations(n: int, rng: np.random.Generator) -> Rotation:
    """Random rotations away from gimbal lock (pitch within +-80 degrees)."""
    angles = rng.uniform([-np.pi, -1.4, -np.pi], [np.pi, 1.4, np.pi], size=(n, 3))
    return Rotation.from_euler("xyz", angles)


def test_theta_is_the_angle_of_the_relative_rotation(rng):
    r_i, r_j = random_rotations(50, rng), random_rotations(50, rng)
    zeros = np.zeros((50, 3))
    theta = pair_features(zeros, r_i.as_quat(), zeros, r_j.as_quat())["theta"]
    np.testing.assert_allclose(theta, (r_i.inv() * r_j).magnitude(), rtol=0, atol=1e-7)


def test_theta_and_d_theta_do_not_depend_on_the_quaternion_sign(rng):
    q_i, q_j = random_rotations(20, rng).as_quat(), random_rotations(20, rng).as_quat()
    pos = rng.normal(size=(20, 3))
    plus = pair_features(pos, q_i, pos, q_j)
    minus = pair_features(pos, -q_i, pos, q_j)
    for name in ("theta", "d_theta"):
        np.testing.assert_allclose(minus[name], plus[name], rtol=0, atol=1e-9)


def test_euler_angles_equal_scipys_extrinsic_xyz(rng):
    rotations = random_rotations(100, rng)
    np.testing.assert_allclose(euler_xyz(rotations.as_quat()), rotations.as_euler("xyz"), rtol=0, atol=1e-9)
    np.testing.assert_allclose(euler_xyz(-rotations.as_quat()), rotations.as_euler("xyz"), rtol=0, atol=1e-9)


def test_d_theta_wraps_each_angle_difference(rng):
    near_pi = Rotation.from_euler("xyz", [[np.pi - 0.1, 0.2, 0.0]])
    near_minus_pi = Rotation.from_euler("xyz", [[-np.pi + 0.1, -0.1, 0.0]])
    zero = np.zeros((1, 3))
    d_theta = pair_features(zero, near_pi.as_quat(), zero, near_minus_pi.as_quat())["d_theta"]
    np.testing.assert_allclose(d_theta, [np.hypot(0.2, 0.3)], atol=1e-9)
    r_i, r_j = random_rotations(30, rng), random_rotations(30, rng)
    zeros = np.zeros((30, 3))
    difference = r_i.as_euler("xyz") - r_j.as_euler("xyz")
    expected = np.linalg.norm(np.angle(np.exp(1j * difference)), axis=1)
    got = pair_features(zeros, r_i.as_quat(), zeros, r_j.as_quat())["d_theta"]
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)


def test_d_is_the_centroid_distance(rng):
    pos_i, pos_j = rng.normal(size=(10, 3)), rng.normal(size=(10, 3))
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (10, 1))
    d = pair_features(pos_i, quat, pos_j, quat)["d"]
    np.testing.assert_allclose(d, [np.linalg.norm(a - b) for a, b in zip(pos_i, pos_j, strict=True)])


def test_interpolation_at_the_sample_times_returns_the_samples(rng):
    times = np.cumsum(rng.uniform(0.02, 0.05, size=15))
    pos, quat = rng.normal(size=(15, 3)), random_rotations(15, rng).as_quat()
    pos_q, quat_q = interpolate_poses(times, pos, quat, times)
    np.testing.assert_allclose(pos_q, pos, atol=1e-12)
    # Up to sign: the stream is put on one hemisphere first.
    np.testing.assert_allclose(np.abs(np.sum(quat_q * quat, axis=1)), 1.0, atol=1e-12)


def test_midpoint_of_a_rotation_about_one_axis_is_half_the_angle():
    times = np.array([0.0, 1.0])
    quat = Rotation.from_euler("z", [[0.0], [1.2]]).as_quat()
    quat[1] *= -1  # the other hemisphere: nlerp must flip it first
    pos = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    pos_q, quat_q = interpolate_poses(times, pos, quat, np.array([0.5]))
    np.testing.assert_allclose(pos_q, [[0.5, 1.0, 1.5]])
    np.testing.assert_allclose(Rotation.from_quat(quat_q).as_euler("xyz"), [[0.0, 0.0, 0.6]], atol=1e-12)


def test_nlerp_stays_close_to_slerp_at_30_hz(rng):
    times = np.arange(10) / 30
    rotations = Rotation.from_rotvec(np.cumsum(rng.normal(scale=0.1, size=(10, 3)), axis=0))
    query = np.linspace(0, times[-1], 100)
    _, quat_q = interpolate_poses(times, np.zeros((10, 3)), rotations.as_quat(), query)
    angle = (Rotation.from_quat(quat_q).inv() * Slerp(times, rotations)(query)).magnitude()
    assert angle.max() < 1e-3


def test_queries_outside_the_stream_are_refused():
    times = np.array([0.0, 1.0])
    with pytest.raises(ValueError, match="query_times"):
        interpolate_poses(times, np.zeros((2, 3)), np.tile([0.0, 0, 0, 1], (2, 1)), np.array([1.5]))


def pose_stream(times: np.ndarray, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pos = offset + np.outer(times, [0.1, 0.0, 0.0])
    quat = Rotation.from_euler("z", times[:, None]).as_quat()
    return times, pos, quat


def test_pose_pair_matrix_has_sorted_pairs_and_the_combinations_features():
    times = np.arange(31) / 30
    poses = {
        "milk": pose_stream(times, np.array([0.0, 0.0, 0.0])),
        "cup": pose_stream(times, np.array([0.0, 1.0, 0.0])),
        "box": pose_stream(times, np.array([0.0, 0.0, 2.0])),
    }
    query = np.arange(100) / 120
    pairs, features = pose_pair_matrix(poses, query, "d+theta+d_theta")
    assert pairs == [("box", "cup"), ("box", "milk"), ("cup", "milk")]
    assert features.shape == (100, 3, 3)
    np.testing.assert_allclose(features[:, :, 0], np.tile([np.sqrt(5.0), 2.0, 1.0], (100, 1)))
    np.testing.assert_allclose(features[:, :, 1:], 0.0, atol=1e-7)  # same orientations
    for combination, names in FEATURE_SETS.items():
        assert pose_pair_matrix(poses, query, combination)[1].shape == (100, 3, len(names))
    with pytest.raises(ValueError, match="combination"):
        pose_pair_matrix(poses, query, "theta")


def test_common_interval_on_offset_clocks():
    audio = 0.0125 + np.arange(1200) / 120  # 0.0125 .. 10.0042 s
    camera = [2.5 + np.arange(300) / 30, 2.0 + np.arange(330) / 30]  # 2.5 .. 12.47 s, 2.0 .. 12.97 s
    assert common_interval(audio, camera) == (2.5, audio[-1])
    with pytest.raises(ValueError, match="overlap"):
        common_interval(audio, [20.0 + np.arange(30) / 30])


def test_align_keeps_only_the_audio_frames_both_streams_cover():
    audio = np.arange(600) / 120  # 0 .. 4.99 s
    times = 1.0 + np.arange(61) / 30  # 1 .. 3 s
    poses = {"a": pose_stream(times, np.zeros(3)), "b": pose_stream(times, np.ones(3))}
    mask = align(audio, poses)
    assert audio[mask][0] == 1.0
    assert audio[mask][-1] == 3.0
    assert mask.sum() == 241
    _, features = pose_pair_matrix(poses, audio[mask], "d")
    np.testing.assert_allclose(features[:, 0, 0], np.sqrt(3.0))
