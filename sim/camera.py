"""Pinhole cameras: intrinsics from fovy and resolution, OpenCV <-> MuJoCo axes.

OpenCV camera axes: x right, y down, z forward. A MuJoCo camera looks along its
-z with y up, so R_world_cv = R_world_mj @ diag(1, -1, -1). Pixel centres sit at
integer + 0.5 in the UV coordinates K maps to, so cx = W / 2, cy = H / 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CV_FROM_MJ = np.diag([1.0, -1.0, -1.0])
MAX_SIZE = (1280, 720)  # the offscreen buffer every world declares


@dataclass(frozen=True)
class CameraSpec:
    """A square-pixel pinhole camera.

    Attributes:
        width, height: pixels (8 .. the world's offscreen buffer, 1280 x 720).
        fovy_deg: vertical field of view in degrees (1 .. 170).
    """

    width: int = 424
    height: int = 240
    fovy_deg: float = 58.0

    def __post_init__(self):
        for name, value, limit in (("width", self.width, MAX_SIZE[0]), ("height", self.height, MAX_SIZE[1])):
            if not isinstance(value, (int, np.integer)) or not 8 <= value <= limit:
                raise ValueError(f"camera {name}={value!r} out of range: expected an integer in 8..{limit} "
                                 "(the offscreen buffer)")
        if not 1.0 <= self.fovy_deg <= 170.0:
            raise ValueError(f"camera fovy_deg={self.fovy_deg!r} out of range: expected 1..170 degrees")

    @property
    def K(self) -> np.ndarray:
        return intrinsics(self.width, self.height, self.fovy_deg)

    @property
    def fovx_deg(self) -> float:
        fy = self.K[1, 1]
        return math.degrees(2.0 * math.atan(self.width / 2.0 / fy))


# RealSense D435 depth stream: 87 x 58 deg; 424x240 is a native depth mode.
D435 = CameraSpec(424, 240, 58.0)


def parse_size(text: str) -> tuple[int, int]:
    """'424x240' -> (424, 240); ValueError naming the text otherwise."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"size {text!r} is not WIDTHxHEIGHT, e.g. 424x240") from None
    return w, h


def intrinsics(width: int, height: int, fovy_deg: float) -> np.ndarray:
    """3x3 K of a square-pixel camera with vertical FOV `fovy_deg` (as MuJoCo renders)."""
    f = (height / 2.0) / math.tan(math.radians(fovy_deg) / 2.0)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def mj_pose_from_cv(T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera pose for MuJoCo (position, wxyz quaternion) from an OpenCV T_world_cam."""
    import mujoco

    T = np.asarray(T_world_cam, dtype=np.float64)
    R_mj = T[:3, :3] @ CV_FROM_MJ
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, R_mj.reshape(-1))
    return T[:3, 3].copy(), quat


def cv_from_mj(pos: np.ndarray, xmat: np.ndarray) -> np.ndarray:
    """OpenCV T_world_cam from a MuJoCo camera's world position and 3x3 (or 9) xmat."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(xmat, dtype=np.float64).reshape(3, 3) @ CV_FROM_MJ
    T[:3, 3] = pos
    return T


def pixel_rays(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W, 3) camera-frame ray directions with z = 1 through every pixel centre."""
    u = (np.arange(width) + 0.5 - K[0, 2]) / K[0, 0]
    v = (np.arange(height) + 0.5 - K[1, 2]) / K[1, 1]
    rays = np.empty((height, width, 3))
    rays[..., 0] = u[None, :]
    rays[..., 1] = v[:, None]
    rays[..., 2] = 1.0
    return rays
