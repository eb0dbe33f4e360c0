"""The paper's pose-pair features (section VI-A) and the alignment of the pose and audio streams (VI-C).

Poses are 6-DOF object poses: centroid positions ``[T, 3]`` in metres and orientations as unit
quaternions ``[T, 4]`` in scipy's scalar-last order ``(x, y, z, w)``. For objects ``i`` and ``j``:

- ``d``: centroid distance ``||C_i - C_j||`` (eq. 4), metres.
- ``theta``: angle of the relative rotation ``2 arccos(|q_i . q_j|)`` (eq. 6), radians in [0, pi]. The
  absolute value, which eq. 6 omits, makes it invariant to the sign of either quaternion (``q`` and
  ``-q`` are the same rotation) and keeps it the smallest angle between the orientations.
- ``d_theta``: norm of the Euler-angle difference (eq. 5), radians. Euler angles are scipy's extrinsic
  ``'xyz'`` convention (roll about x, then pitch about y, then yaw about z, all about the fixed axes;
  pitch in [-pi/2, pi/2]) and each angle difference is wrapped to [-pi, pi] before the norm. Near
  pitch +-pi/2 (gimbal lock) roll and yaw are ill-defined, and so is this feature.

The pose streams (30 Hz) are interpolated to the audio frame times (120 Hz), as the paper does,
linearly: positions component by component, quaternions by normalised linear interpolation (nlerp):
the samples are first flipped onto one hemisphere (each has a non-negative dot product with its
predecessor), their components are interpolated linearly and the result is renormalised. Between
samples this follows the same great-circle arc as slerp, at a slightly non-uniform angular rate (the
midpoint is exact); at the samples it returns the samples. Only the interval that every stream covers
is kept (:func:`common_interval`, :func:`align`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

FEATURE_SETS: dict[str, tuple[str, ...]] = {
    "d": ("d",),
    "d+theta": ("d", "theta"),
    "d+d_theta": ("d", "d_theta"),
    "d+theta+d_theta": ("d", "theta", "d_theta"),
}
"""The paper's video feature combinations (Tables II, III) and the pair features each concatenates."""

Pose = tuple[np.ndarray, np.ndarray, np.ndarray]
"""One object's pose stream: times ``[T]`` s, positions ``[T, 3]`` m, quaternions ``[T, 4]`` (x, y, z, w)."""


def _unit_quaternions(quat: np.ndarray, name: str) -> np.ndarray:
    quat = np.asarray(quat, dtype=np.float64)
    if quat.ndim != 2 or quat.shape[1] != 4:
        raise ValueError(f"{name}: expected quaternions [T, 4] (x, y, z, w), got shape {quat.shape}")
    norm = np.linalg.norm(quat, axis=1, keepdims=True)
    if np.any(norm == 0):
        raise ValueError(f"{name}: a quaternion is zero")
    return quat / norm


def _positions(pos: np.ndarray, name: str) -> np.ndarray:
    pos = np.asarray(pos, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"{name}: expected positions [T, 3], got shape {pos.shape}")
    return pos


def euler_xyz(quat: np.ndarray) -> np.ndarray:
    """Extrinsic ``'xyz'`` Euler angles (roll, pitch, yaw) of unit quaternions ``[T, 4]``, ``[T, 3]`` radians.

    The rotation is ``Rz(yaw) Ry(pitch) Rx(roll)``; roll and yaw are in [-pi, pi], pitch in [-pi/2, pi/2].
    """
    x, y, z, w = np.moveaxis(quat, -1, 0)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def pair_features(
    pos_i: np.ndarray, quat_i: np.ndarray, pos_j: np.ndarray, quat_j: np.ndarray
) -> dict[str, np.ndarray]:
    """The paper's features of one object pair at each of ``T`` common time steps.

    Args:
        pos_i: Centroids of object ``i``, ``[T, 3]`` metres.
        quat_i: Orientations of object ``i``, ``[T, 4]`` quaternions ``(x, y, z, w)`` (normalised here).
        pos_j: Centroids of object ``j``, ``[T, 3]`` metres.
        quat_j: Orientations of object ``j``, ``[T, 4]``.

    Returns:
        ``{"d": [T] metres, "theta": [T] radians in [0, pi], "d_theta": [T] radians}`` (module notes).
    """
    pos_i, pos_j = _positions(pos_i, "pos_i"), _positions(pos_j, "pos_j")
    quat_i, quat_j = _unit_quaternions(quat_i, "quat_i"), _unit_quaternions(quat_j, "quat_j")
    if not pos_i.shape[0] == quat_i.shape[0] == pos_j.shape[0] == quat_j.shape[0]:
        raise ValueError("pos_i, quat_i, pos_j, quat_j: must have the same number of time steps")
    dot = np.abs(np.sum(quat_i * quat_j, axis=1))
    euler_difference = euler_xyz(quat_i) - euler_xyz(quat_j)
    wrapped = (euler_difference + np.pi) % (2 * np.pi) - np.pi
    return {
        "d": np.linalg.norm(pos_i - pos_j, axis=1),
        "theta": 2 * np.arccos(np.clip(dot, 0.0, 1.0)),
        "d_theta": np.linalg.norm(wrapped, axis=1),
    }


def interpolate_poses(
    times: np.ndarray, pos: np.ndarray, quat: np.ndarray, query_times: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One object's pose at ``query_times``: linear positions, nlerp quaternions (module notes).

    Args:
        times: Sample times ``[T]`` in seconds, strictly increasing.
        pos: Positions ``[T, 3]`` metres.
        quat: Quaternions ``[T, 4]`` ``(x, y, z, w)``.
        query_times: ``[Q]`` seconds, within ``[times[0], times[-1]]``.

    Returns:
        Positions ``[Q, 3]`` and unit quaternions ``[Q, 4]``.
    """
    times = np.asarray(times, dtype=np.float64)
    query_times = np.asarray(query_times, dtype=np.float64)
    pos, quat = _positions(pos, "pos"), _unit_quaternions(quat, "quat")
    if times.ndim != 1 or times.size == 0 or not pos.shape[0] == quat.shape[0] == times.size:
        raise ValueError(f"times: expected [T] matching pos and quat, got shape {times.shape}")
    if np.any(np.diff(times) <= 0):
        raise ValueError("times: must be strictly increasing")
    if query_times.size and (query_times.min() < times[0] or query_times.max() > times[-1]):
        raise ValueError(f"query_times: must lie within [{times[0]}, {times[-1]}] s")
    flips = np.sum(quat[1:] * quat[:-1], axis=1) < 0
    signs = np.concatenate([[1.0], np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)])
    quat = quat * signs[:, None]
    pos_q = np.stack([np.interp(query_times, times, pos[:, a]) for a in range(3)], axis=1)
    quat_q = np.stack([np.interp(query_times, times, quat[:, a]) for a in range(4)], axis=1)
    return pos_q, quat_q / np.linalg.norm(quat_q, axis=1, keepdims=True)


def pose_pair_matrix(
    poses: Mapping[str, Pose], times_s: np.ndarray, combination: str
) -> tuple[list[tuple[str, str]], np.ndarray]:
    """The features of every object pair at the given times, for one of :data:`FEATURE_SETS`.

    Args:
        poses: Object name to its pose stream ``(times [T_o] s, positions [T_o, 3], quaternions [T_o, 4])``.
        times_s: ``[T]`` seconds at which to evaluate, inside every stream (see :func:`align`).
        combination: A key of :data:`FEATURE_SETS`, e.g. ``"d+theta"``.

    Returns:
        The pairs ``(a, b)``, ``a < b``, over the sorted names, and features ``[T, n_pairs, k]`` float64
        with ``k = len(FEATURE_SETS[combination])`` in that order.
    """
    if combination not in FEATURE_SETS:
        raise ValueError(f"combination: expected one of {sorted(FEATURE_SETS)}, got {combination!r}")
    if len(poses) < 2:
        raise ValueError(f"poses: need at least two objects, got {len(poses)}")
    names = sorted(poses)
    at_times = {name: interpolate_poses(*poses[name], times_s) for name in names}
    pairs = [(a, b) for n, a in enumerate(names) for b in names[n + 1 :]]
    columns = []
    for a, b in pairs:
        features = pair_features(*at_times[a], *at_times[b])
        columns.append(np.stack([features[f] for f in FEATURE_SETS[combination]], axis=1))
    return pairs, np.stack(columns, axis=1)


def common_interval(audio_times: np.ndarray, pose_times: list[np.ndarray]) -> tuple[float, float]:
    """The interval that every stream covers: the latest start and the earliest end, in seconds.

    Args:
        audio_times: Audio (feature frame) times ``[T_a]`` in seconds, on the same clock as the poses.
        pose_times: Each pose stream's sample times ``[T_o]`` in seconds.

    Raises:
        ValueError: A stream is empty or the streams do not overlap.
    """
    streams = [
        np.asarray(audio_times, dtype=np.float64),
        *(np.asarray(t, dtype=np.float64) for t in pose_times),
    ]
    if any(t.size == 0 for t in streams):
        raise ValueError("audio_times, pose_times: every stream needs at least one time")
    start = max(float(t.min()) for t in streams)
    end = min(float(t.max()) for t in streams)
    if start > end:
        raise ValueError(
            f"audio_times, pose_times: the streams do not overlap (latest start {start} s > {end} s)"
        )
    return start, end


def align(audio_feature_times: np.ndarray, poses: Mapping[str, Pose]) -> np.ndarray:
    """Which audio frames lie in the interval that audio and every pose stream cover, ``[T_a]`` bool.

    The paper discards the points outside it; ``pose_pair_matrix(poses, times[mask], ...)`` then
    interpolates the poses at the frames kept.

    Args:
        audio_feature_times: Audio frame times ``[T_a]`` in seconds (e.g. ``htk_mfcc.frame_times``).
        poses: Object name to its pose stream, as for :func:`pose_pair_matrix`.
    """
    times = np.asarray(audio_feature_times, dtype=np.float64)
    start, end = common_interval(times, [pose[0] for pose in poses.values()])
    return (times >= start) & (times <= end)
