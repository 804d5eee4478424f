"""Camera geometry in numpy: depth <-> point maps, normals, focal/shift recovery.

Conventions (docs/frame-format.md): OpenCV camera frame (x right, y down, z forward),
metres, z-depth, intrinsics ``K`` 3x3 in pixels with pixel centres at
integer + 0.5 (pixel (row i, col j) has image coordinates u = j + 0.5,
v = i + 0.5). Invalid depth (0, negative, NaN, +inf) becomes a point with all
three coordinates +inf, which is the "no surface" marker every consumer tests
with ``np.isfinite(points).all(-1)``.

Only numpy and scipy are imported here: the ONNX runtime uses this module on
machines without torch.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.optimize import least_squares

from optigeo.intrinsics import check_intrinsics


class FocalShift(NamedTuple):
    """Result of :func:`recover_focal_shift`.

    focal: focal length in pixels (shared by x and y).
    shift: z shift to add to the affine point map's z to make it projective.
    """

    focal: float
    shift: float


def intrinsics_from_fov(width: int, height: int, fov_x_deg: float | None = None,
                        fov_y_deg: float | None = None) -> np.ndarray:
    """Pinhole K (3x3, pixels) with square pixels and the principal point at the centre.

    Give exactly one of ``fov_x_deg`` (horizontal) or ``fov_y_deg`` (vertical), in
    degrees in (0, 180).
    """
    if width <= 0 or height <= 0:
        raise ValueError(f"width/height must be > 0, got {width}x{height}")
    if (fov_x_deg is None) == (fov_y_deg is None):
        raise ValueError("intrinsics_from_fov: give exactly one of fov_x_deg, fov_y_deg")
    fov = fov_x_deg if fov_x_deg is not None else fov_y_deg
    if not 0.0 < fov < 180.0:
        raise ValueError(f"fov: {fov} deg is outside the allowed range (0, 180)")
    extent = width if fov_x_deg is not None else height
    f = 0.5 * extent / math.tan(math.radians(fov) / 2.0)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def fov_from_intrinsics(K: np.ndarray, width: int, height: int) -> tuple[float, float]:
    """(fov_x, fov_y) in degrees of a centred pinhole camera."""
    K = check_intrinsics(K, "fov_from_intrinsics")
    return (math.degrees(2 * math.atan(0.5 * width / K[0, 0])),
            math.degrees(2 * math.atan(0.5 * height / K[1, 1])))


def pixel_grid(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre image coordinates (u, v), each HxW float64, u = col + 0.5."""
    u = np.arange(width, dtype=np.float64) + 0.5
    v = np.arange(height, dtype=np.float64) + 0.5
    uu, vv = np.meshgrid(u, v, indexing="xy")
    return uu, vv


def depth_to_points(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Back-project an HxW z-depth map (metres) to an HxWx3 camera-frame point map.

    Invalid depth (<= 0 or non-finite) gives +inf in all three coordinates.
    The z channel equals the input depth bit for bit where valid.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"depth: expected an HxW array, got shape {depth.shape}")
    K = check_intrinsics(K, "depth_to_points")
    uu, vv = pixel_grid(*depth.shape)
    valid = np.isfinite(depth) & (depth > 0)
    z = np.where(valid, depth, 1.0).astype(np.float64)
    x = (uu - K[0, 2] - K[0, 1] * (vv - K[1, 2]) / K[1, 1]) / K[0, 0] * z
    y = (vv - K[1, 2]) / K[1, 1] * z
    pts = np.stack([x, y, z], axis=-1).astype(depth.dtype if depth.dtype.kind == "f" else np.float64)
    pts[..., 2] = np.where(valid, depth, 1.0)
    pts[~valid] = np.inf
    return pts


def points_to_depth(points: np.ndarray) -> np.ndarray:
    """z-depth (HxW) of an HxWx3 point map; non-finite points give +inf."""
    points = np.asarray(points)
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(f"points: expected HxWx3, got shape {points.shape}")
    valid = np.isfinite(points).all(-1) & (points[..., 2] > 0)
    return np.where(valid, points[..., 2], np.inf)


def project_points(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Project (..., 3) camera-frame points to (..., 2) image coordinates (u, v) in pixels."""
    K = check_intrinsics(K, "project_points")
    p = np.asarray(points, dtype=np.float64)
    uvw = p @ K.T
    return uvw[..., :2] / uvw[..., 2:3]


def normals_from_points(points: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Unit surface normals (HxWx3) from central differences, facing the camera (n_z < 0).

    Returns (normals, valid): a pixel is valid when it and its four neighbours
    are finite (and in ``mask`` if given); invalid normals are 0.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 3 or p.shape[-1] != 3:
        raise ValueError(f"points: expected HxWx3, got shape {p.shape}")
    ok = np.isfinite(p).all(-1)
    if mask is not None:
        ok &= np.asarray(mask, dtype=bool)
    q = np.where(ok[..., None], p, 0.0)
    valid = np.zeros_like(ok)
    valid[1:-1, 1:-1] = ok[1:-1, 1:-1] & ok[:-2, 1:-1] & ok[2:, 1:-1] & ok[1:-1, :-2] & ok[1:-1, 2:]
    dx = np.zeros_like(q)
    dy = np.zeros_like(q)
    dx[:, 1:-1] = q[:, 2:] - q[:, :-2]
    dy[1:-1] = q[2:] - q[:-2]
    n = np.cross(dy, dx)  # y x x = -z: a fronto-parallel plane gives (0, 0, -1)
    norm = np.linalg.norm(n, axis=-1)
    valid &= norm > 0
    n = np.where(valid[..., None], n / np.where(norm > 0, norm, 1.0)[..., None], 0.0)
    return n, valid


def _centred_uv(height: int, width: int, cx: float | None, cy: float | None) -> tuple[np.ndarray, np.ndarray]:
    uu, vv = pixel_grid(height, width)
    return uu - (width / 2.0 if cx is None else cx), vv - (height / 2.0 if cy is None else cy)


def recover_focal_shift(points: np.ndarray, mask: np.ndarray | None = None, max_points: int = 4096,
                        cx: float | None = None, cy: float | None = None) -> FocalShift:
    """Focal (pixels) and z-shift of an affine point map (MoGe-style), by least squares.

    The point map is assumed to equal s * P + (0, 0, t) for a true camera-frame map P
    with square pixels and principal point (cx, cy) (image centre by default).
    Solves  min_{f, d} sum_i || f * (x_i, y_i) / (z_i + d) - (u_i - cx, v_i - cy) ||^2
    on at most ``max_points`` valid pixels (strided subsample), f eliminated in
    closed form for the initial guess, then a joint Levenberg-Marquardt solve.

    Raises ValueError if fewer than 2 valid pixels remain.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 3 or p.shape[-1] != 3:
        raise ValueError(f"points: expected HxWx3, got shape {p.shape}")
    h, w = p.shape[:2]
    ok = np.isfinite(p).all(-1)
    if mask is not None:
        ok &= np.asarray(mask, dtype=bool)
    du, dv = _centred_uv(h, w, cx, cy)
    idx = np.flatnonzero(ok)
    if idx.size < 2:
        raise ValueError(f"recover_focal_shift: need >= 2 valid points, got {idx.size}")
    idx = idx[:: max(1, idx.size // max_points)]
    xy = p.reshape(-1, 3)[idx, :2]
    z = p.reshape(-1, 3)[idx, 2]
    uv = np.stack([du.ravel()[idx], dv.ravel()[idx]], axis=-1)

    def best_f(d: float) -> float:
        q = xy / (z + d)[:, None]
        return float((q * uv).sum() / max((q * q).sum(), 1e-300))

    # Shift must keep every z + d > 0; start a little in front of the nearest point.
    d0 = max(0.0, -z.min() + 1e-3 * (np.ptp(z) + 1e-6))
    f0 = best_f(d0)

    def residual(x: np.ndarray) -> np.ndarray:
        f, d = x
        return (f * xy / np.maximum(z + d, 1e-12)[:, None] - uv).ravel()

    sol = least_squares(residual, x0=np.array([f0, d0]), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return FocalShift(float(sol.x[0]), float(sol.x[1]))
