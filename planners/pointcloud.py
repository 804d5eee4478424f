"""Depth image -> pixel rays and world points (numpy only).

Conventions: OpenCV camera axes (x right, y down, z forward), K (3, 3) in pixels,
the centre of pixel (row i, col j) at (u, v) = (j + 0.5, i + 0.5); depth is planar
z-depth in metres, float32, 0.0 (or non-finite) = no return. T_world_cam (4, 4)
maps camera coordinates to world coordinates.
"""

from __future__ import annotations

import numpy as np

from optigeo.intrinsics import check_intrinsics


def check_camera(depth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray) -> None:
    """Raise ValueError when depth, K or T_world_cam do not have the documented form."""
    if not isinstance(depth, np.ndarray) or depth.ndim != 2:
        raise ValueError(f"depth: expected a 2D (H, W) float array, got {getattr(depth, 'shape', type(depth))}")
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth: expected float32 metres, got dtype {depth.dtype}")
    check_intrinsics(K, "camera frame")
    if np.shape(T_world_cam) != (4, 4):
        raise ValueError(f"T_world_cam: expected shape (4, 4), got {np.shape(T_world_cam)}")


def strided_pixel_rays(K: np.ndarray, shape: tuple[int, int], stride: int = 1) -> np.ndarray:
    """Camera-frame rays with z = 1 of every `stride`-th pixel, flattened row-major.

    Returns (N, 3) float64 with N = ceil(H / stride) * ceil(W / stride); a pixel of
    depth z sits at z * ray. (sim.camera.pixel_rays gives every pixel as (H, W, 3).)
    """
    h, w = shape
    v = np.arange(0, h, stride, dtype=np.float64) + 0.5
    u = np.arange(0, w, stride, dtype=np.float64) + 0.5
    uu, vv = np.meshgrid(u, v)
    pix = np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)], axis=1)
    return pix @ np.linalg.inv(np.asarray(K, dtype=np.float64)).T


def depth_to_points(depth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, stride: int = 1) -> np.ndarray:
    """World points (M, 3) metres of the valid (finite, > 0) pixels of every `stride`-th pixel."""
    check_camera(depth, K, T_world_cam)
    rays = strided_pixel_rays(K, depth.shape, stride)
    d = depth[::stride, ::stride].ravel().astype(np.float64)
    ok = np.isfinite(d) & (d > 0)
    T = np.asarray(T_world_cam, dtype=np.float64)
    return T[:3, 3] + (d[ok, None] * rays[ok]) @ T[:3, :3].T


class RayCache:
    """Caches `strided_pixel_rays` for the last (K, shape, stride) so a fixed camera pays once."""

    def __init__(self) -> None:
        self._key: tuple | None = None
        self._rays: np.ndarray | None = None

    def get(self, K: np.ndarray, shape: tuple[int, int], stride: int) -> np.ndarray:
        """(N, 3) rays of `strided_pixel_rays(K, shape, stride)`."""
        key = (np.asarray(K, dtype=np.float64).tobytes(), tuple(shape), stride)
        if key != self._key:
            self._rays = strided_pixel_rays(K, shape, stride)
            self._key = key
        return self._rays
