"""Hand-built analytic Frames with known geometry, for tests and for developing the
sensor models without a renderer: planes, a glass pane before a wall, a mirror,
a foreground box, and a ray-cast tabletop of glass cylinders.
"""

from __future__ import annotations

import math

import numpy as np

from sim.camera import intrinsics
from sim.frame import Frame
from worlds.optics import CLASS_INDEX

Box = tuple[float, float, float, float]  # (u0, u1, v0, v1) as fractions of width / height


def make_frame(depth: np.ndarray, classes: np.ndarray, K: np.ndarray,
               depth_behind: np.ndarray | None = None, depth_mirror: np.ndarray | None = None) -> Frame:
    """A Frame from depth (H, W) and class-index (H, W) maps; behind defaults to depth
    off glass, mirror depth to NaN."""
    depth = depth.astype(np.float32)
    h, w = depth.shape
    behind = depth.copy() if depth_behind is None else depth_behind.astype(np.float32)
    mirror = np.full((h, w), np.nan, np.float32) if depth_mirror is None else depth_mirror.astype(np.float32)
    return Frame(rgb=np.zeros((h, w, 3), np.uint8), depth=depth, depth_behind=behind, depth_mirror=mirror,
                 geom=np.where(np.isfinite(depth), 0, -1).astype(np.int32), classes=classes.astype(np.int8),
                 K=np.asarray(K, np.float64), T_world_cam=np.eye(4))


def _box_mask(h: int, w: int, box: Box) -> np.ndarray:
    m = np.zeros((h, w), bool)
    m[int(box[2] * h):int(box[3] * h), int(box[0] * w):int(box[1] * w)] = True
    return m


def plane_frame(z: float, width: int = 424, height: int = 240, fovy_deg: float = 58.0) -> Frame:
    """A fronto-parallel opaque plane at z-depth z (m)."""
    depth = np.full((height, width), z, np.float32)
    return make_frame(depth, np.full((height, width), CLASS_INDEX["opaque"]), intrinsics(width, height, fovy_deg))


def region_frame(z_bg: float, z_region: float, cls: str, box: Box = (0.3, 0.7, 0.25, 0.75),
                 width: int = 424, height: int = 240, z_mirror: float = math.nan) -> Frame:
    """A wall at z_bg with a fronto-parallel rectangle `box` at z_region of class `cls`.

    transparent: depth_behind is the wall there; mirror: depth_mirror = z_mirror there.
    """
    region = _box_mask(height, width, box)
    depth = np.where(region, z_region, z_bg).astype(np.float32)
    classes = np.where(region, CLASS_INDEX[cls], CLASS_INDEX["opaque"])
    behind = np.where(region & (cls == "transparent"), z_bg, depth)
    mirror = np.where(region & (cls == "mirror"), z_mirror, np.nan)
    return make_frame(depth, classes, intrinsics(width, height, 58.0), behind, mirror)


def tabletop_glass_frame(rng: np.random.Generator, width: int = 424, height: int = 240) -> Frame:
    """Ray-cast proxy of a glassware tabletop: camera 0.3-0.6 m above a table, pitched
    down 25-50 deg; 3-6 glass cylinders (r 3-5 cm, h 8-20 cm) at 0.4-1.0 m; a wall
    1.2-2.0 m ahead. depth_behind is the table or wall seen through the glass."""
    K = intrinsics(width, height, 58.0)
    cam_h, pitch = rng.uniform(0.3, 0.6), math.radians(rng.uniform(25, 50))
    x_wall = rng.uniform(1.2, 2.0)
    # camera-to-world rotation: x_c -> -y_w, z_c -> forward and down, y_c = z_c x x_c
    zc = np.array([math.cos(pitch), 0.0, -math.sin(pitch)])
    xc = np.array([0.0, -1.0, 0.0])
    R = np.stack([xc, np.cross(zc, xc), zc], axis=1)
    u = (np.arange(width) + 0.5 - K[0, 2]) / K[0, 0]
    v = (np.arange(height) + 0.5 - K[1, 2]) / K[1, 1]
    q = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((1, 1))), -1)  # (H, W, 3)
    d = q @ R.T  # world directions; the ray parameter t is then the planar z-depth
    o = np.array([0.0, 0.0, cam_h])
    with np.errstate(divide="ignore", invalid="ignore"):
        t_table = np.where(d[..., 2] < 0, -o[2] / d[..., 2], np.inf)
        t_table[(o[0] + t_table * d[..., 0]) > x_wall] = np.inf
        t_wall = np.where(d[..., 0] > 0, (x_wall - o[0]) / d[..., 0], np.inf)
    behind = np.minimum(t_table, t_wall)
    glass = np.full(behind.shape, np.inf)
    for _ in range(rng.integers(3, 7)):
        dist, side = rng.uniform(0.4, 1.0), rng.uniform(-0.35, 0.35)
        r, hgt = rng.uniform(0.03, 0.05), rng.uniform(0.08, 0.2)
        cx, cy = dist, side * dist
        a = d[..., 0] ** 2 + d[..., 1] ** 2
        b = 2 * (d[..., 0] * (o[0] - cx) + d[..., 1] * (o[1] - cy))
        c = (o[0] - cx) ** 2 + (o[1] - cy) ** 2 - r * r
        disc = b * b - 4 * a * c
        with np.errstate(invalid="ignore"):
            t = (-b - np.sqrt(disc)) / (2 * a)
        zhit = o[2] + t * d[..., 2]
        ok = (disc > 0) & (t > 0) & (zhit >= 0) & (zhit <= hgt) & (t < behind)
        glass = np.where(ok, np.minimum(glass, t), glass)
    is_glass = np.isfinite(glass)
    depth = np.where(is_glass, glass, behind)
    classes = np.where(is_glass, CLASS_INDEX["transparent"], np.where(np.isfinite(depth), CLASS_INDEX["opaque"], -1))
    return make_frame(depth, classes, K, behind)
