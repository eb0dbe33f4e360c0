"""Joint torques of a 7-joint arm during a behavior (the proprioception stream, N m at 500 Hz).

``tau = G(q) + I qdd + b qd`` for the arm itself (the same for every object), plus ``J(q)^T F`` for
what the gripper feels: the object's weight and inertia while carried, contact forces while pressing,
poking, pushing or tapping, and the squeeze of the fingers; plus sensor noise and a slowly drifting
per-trial bias. ``q`` follows the gripper: a fixed linear map of its (x, z) and aperture (a stand-in for
inverse kinematics that keeps the lever arms smooth in the pose).
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from mmnet.data.cy101.synth.motion import OPEN_M, RATE_HZ, Motion

N_JOINTS = 7
G = 9.81
# q = Q0 + POSE @ [x, z, aperture]: each joint's angle as the gripper moves, radians
Q0 = np.array([0.3, -0.6, 0.1, 1.2, -0.2, 0.4, 0.0])
POSE = np.array(
    [
        [1.5, 0.2, 0.0],
        [0.4, -2.0, 0.0],
        [0.8, 0.3, 0.0],
        [-0.5, 2.5, 0.0],
        [0.6, -0.4, 0.0],
        [0.2, 0.9, 0.0],
        [0.0, 0.0, 6.0],
    ]
)
LINK_GRAVITY = np.array([0.5, 9.0, 1.2, 4.0, 0.6, 0.8, 0.05])
"""Gravity torque amplitude of the arm's own links per joint, N m."""
INERTIA = np.array([0.4, 0.6, 0.15, 0.3, 0.05, 0.04, 0.01])
VISCOUS = np.array([0.8, 1.0, 0.4, 0.6, 0.2, 0.15, 0.05])
LEVER = np.array([0.10, 0.55, 0.08, 0.32, 0.05, 0.10, 0.0])
"""Lever arm of a vertical force at the gripper about each joint at the reference pose, metres."""
FINGER_SPRING = 3.0
"""Return-spring stiffness of the fingers, N m per metre of opening."""


def joint_angles(motion: Motion) -> np.ndarray:
    """``[N, 7]`` joint angles following the gripper."""
    pose = np.column_stack([motion.gripper, motion.aperture])
    return Q0 + pose @ POSE.T


def behavior_torques(
    motion: Motion, mass_kg: float, rng: np.random.Generator, noise_nm: float = 0.04
) -> np.ndarray:
    """``[N, 7]`` float32 joint torques in N m."""
    dt = 1.0 / RATE_HZ
    q = joint_angles(motion)
    qd = np.gradient(q, dt, axis=0)
    qdd = np.gradient(qd, dt, axis=0)
    arm = LINK_GRAVITY * np.cos(q) + INERTIA * qdd + VISCOUS * qd
    # forces on the gripper: the carried object's weight and inertia, and contact reactions
    held = motion.held[:, None]
    load_x = -held[:, 0] * mass_kg * motion.accel[:, 0]
    load_z = -held[:, 0] * mass_kg * (G + motion.accel[:, 1])
    fx = load_x + motion.force[:, 0]
    fz = load_z + motion.force[:, 1]
    lever_z = LEVER * np.cos(q - Q0)
    lever_x = LEVER * np.sin(q - Q0 + 0.6)
    contact = lever_z * fz[:, None] + lever_x * fx[:, None]
    # the finger joint feels the squeeze and the return spring of fingers held apart by the object
    contact[:, 6] += 0.02 * motion.grip_force + FINGER_SPRING * (OPEN_M - motion.aperture)
    bias = rng.normal(0.0, 0.05, N_JOINTS)
    drift = signal.lfilter([0.002], [1.0, -0.998], rng.standard_normal((len(motion.t), N_JOINTS)), axis=0)
    noise = rng.normal(0.0, noise_nm, (len(motion.t), N_JOINTS))
    return (arm + contact + bias + 2.0 * drift + noise).astype(np.float32)
