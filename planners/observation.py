"""A depth frame as Nav2's costmap layers see it: one observation of marking and clearing
points (nav2_costmap_2d ObservationBuffer + ObstacleLayer semantics, numpy only).

Nav2 turns the depth image into a cloud (a pixel without a return is NaN), and
`ObservationBuffer::bufferCloud` keeps only points with
min_obstacle_height <= z <= max_obstacle_height (NaN fails both tests) for marking *and*
clearing; the layers then mark those within [obstacle_min_range, obstacle_max_range) of
the sensor (3D) and clear along the ray to every kept point. So a missing return or a
floor point clears nothing. Two `CostmapConfig` switches widen the clearing set to the
legacy behaviour: `clear_out_of_band` (every valid return clears along its ray) and
`clear_missing_returns` (a pixel without a return clears out to `raytrace_max_range`
horizontally).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from planners.config import CostmapConfig
from planners.pointcloud import RayCache, check_camera


class Observation(NamedTuple):
    """origin: (3,) sensor position, world metres; mark: (M, 3) world points that mark;
    clear: (C, 3) world end points of the clearing rays (all from `origin`)."""

    origin: np.ndarray
    mark: np.ndarray
    clear: np.ndarray


def in_height_band(points: np.ndarray, cfg: CostmapConfig) -> np.ndarray:
    """(...,) bool: min_obstacle_height <= z <= max_obstacle_height of (..., 3) world points (NaN: False)."""
    z = np.asarray(points)[..., 2]
    return (z >= cfg.min_obstacle_height) & (z <= cfg.max_obstacle_height)


def in_marking_range(points: np.ndarray, origin: np.ndarray, cfg: CostmapConfig) -> np.ndarray:
    """(...,) bool: 3D distance from `origin` in [obstacle_min_range, obstacle_max_range) (NaN: False)."""
    r2 = np.sum((np.asarray(points) - np.asarray(origin).reshape(3)) ** 2, axis=-1)
    return (r2 < cfg.obstacle_max_range ** 2) & (r2 >= cfg.obstacle_min_range ** 2)


def make_observation(depth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, cfg: CostmapConfig,
                     rays: RayCache | None = None) -> Observation:
    """The observation of a depth frame, every `cfg.pixel_stride`-th pixel.

    depth: (H, W) float metres (planar z-depth), 0 / non-finite = no return (a NaN point);
    K (3, 3); T_world_cam (4, 4). `rays` caches the pixel rays of a fixed camera.
    """
    check_camera(depth, K, T_world_cam)
    T = np.asarray(T_world_cam, dtype=np.float64)
    ray = (rays or RayCache()).get(K, depth.shape, cfg.pixel_stride) @ T[:3, :3].T  # (N, 3) per unit depth
    d = depth[::cfg.pixel_stride, ::cfg.pixel_stride].ravel().astype(np.float64)
    d[~(np.isfinite(d) & (d > 0))] = np.nan
    return cloud_observation(T[:3, 3], T[:3, 3] + d[:, None] * ray, cfg, missing_dirs=ray[np.isnan(d)])


def cloud_observation(origin: np.ndarray, points: np.ndarray, cfg: CostmapConfig,
                      missing_dirs: np.ndarray | None = None) -> Observation:
    """The observation of a world-frame cloud seen from `origin` (3,).

    points: (N, 3) metres; a row with a NaN is a pixel without a return (dropped, as Nav2
    drops it). missing_dirs: (M, 3) world directions of those pixels, used only with
    `cfg.clear_missing_returns` (rays to raytrace_max_range horizontally).
    """
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    in_band = in_height_band(pts, cfg)
    mark = pts[in_band & in_marking_range(pts, origin, cfg)]
    clear = [pts if cfg.clear_out_of_band else pts[in_band]]
    if cfg.clear_missing_returns and missing_dirs is not None and len(missing_dirs):
        miss = np.asarray(missing_dirs, dtype=np.float64).reshape(-1, 3)
        h = np.hypot(miss[:, 0], miss[:, 1])
        miss, h = miss[h > 1e-9], h[h > 1e-9]
        clear.append(origin + (cfg.raytrace_max_range / h)[:, None] * miss)
    return Observation(origin, mark, np.concatenate(clear, axis=0))
