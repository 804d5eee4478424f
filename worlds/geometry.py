"""Small rigid-transform helpers shared by generators, renderers and planners.

Camera poses are `T_world_cam` 4x4 matrices with OpenCV camera axes
(x right, y down, z forward); positions in metres.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from worlds.world import Pose2D


def look_at(eye: Sequence[float], target: Sequence[float],
            up: Sequence[float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera pose at `eye` (3,) looking at `target` (3,), metres.

    Returns:
        T_world_cam (4, 4) float64, OpenCV axes (x right, y down, z forward).

    Raises:
        ValueError: if eye and target coincide.
    """
    eye = np.asarray(eye, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - eye
    norm = np.linalg.norm(forward)
    if norm < 1e-9:
        raise ValueError(f"look_at: eye {eye.tolist()} and target coincide")
    z = forward / norm
    up = np.asarray(up, dtype=np.float64)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:  # looking straight along `up`: pick any right vector
        x = np.cross(z, np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def camera_from_pose2d(pose: Pose2D, height: float) -> np.ndarray:
    """Horizontal camera at `height` metres above a floor pose, looking along its yaw.

    Returns:
        T_world_cam (4, 4) float64, OpenCV axes.
    """
    eye = np.array([pose.x, pose.y, height], dtype=np.float64)
    target = eye + np.array([math.cos(pose.yaw), math.sin(pose.yaw), 0.0])
    return look_at(eye, target)


def yaw_quat(yaw: float) -> list[float]:
    """MuJoCo quaternion (w, x, y, z) of a rotation by `yaw` radians about +z."""
    return [math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)]


def mat_to_quat(R: np.ndarray) -> list[float]:
    """MuJoCo quaternion (w, x, y, z) of a 3x3 rotation matrix (columns = local axes)."""
    R = np.asarray(R, dtype=np.float64)
    w = math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2.0
    x = math.copysign(math.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2.0, R[2, 1] - R[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2.0, R[0, 2] - R[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2.0, R[1, 0] - R[0, 1])
    q = np.array([w, x, y, z])
    return (q / np.linalg.norm(q)).tolist()


def facing_quat(normal_xy: Sequence[float]) -> list[float]:
    """Quaternion of a wall-mounted panel whose local +Z points along the horizontal
    `normal_xy` (2,), local +Y is world up and local +X runs along the wall."""
    n = np.array([normal_xy[0], normal_xy[1], 0.0], dtype=np.float64)
    n /= np.linalg.norm(n)
    up = np.array([0.0, 0.0, 1.0])
    t = np.cross(up, n)
    return mat_to_quat(np.column_stack([t, up, n]))


def rot2(yaw: float) -> np.ndarray:
    """2x2 rotation matrix of `yaw` radians."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])
