"""Obstacle layers: the legacy rolling window (`ObstacleLayer`) and Nav2's 2D obstacle
layer on a fixed grid (`Nav2ObstacleLayer`, the global costmap's).

Legacy `ObstacleLayer`, per update (all vectorised):
1. clear: every sampled pixel ray clears the cells along its floor projection from
   the sensor to its end, the end being the nearest of: the return (end cell kept,
   as Nav2's raytraceLine), `raytrace_max_range` horizontally, where the ray meets
   the floor (z = 0 in the world), or where it leaves the top of the obstacle band
   (`max_obstacle_height`). Rays with no return (0.0 / non-finite) clear too when
   `clear_missing_returns` is set, so a glass pane that leaks the background or
   returns nothing gets its cells cleared (Nav2 does not: see planners/observation.py;
   `clear_out_of_band` off keeps rays to out-of-band returns from clearing).
2. mark: returns with min_obstacle_height <= z <= max_obstacle_height and 3D range
   in [obstacle_min_range, obstacle_max_range) become lethal. Marks win over clears.

Rays sharing an azimuth (within 0.25 deg) clear the union of their segments, which
is the longest one, so only that ray is traced; this keeps an update at ~ms scale.

`Nav2ObstacleLayer` follows nav2_costmap_2d ObstacleLayer exactly: clear along the
integer Bresenham line from the sensor's cell to each clearing point's cell (end cell
included, cut at raytrace_max_range), then mark, then free the footprint.
"""

from __future__ import annotations

import math

import numpy as np

from planners.config import CostmapConfig
from planners.observation import Observation
from planners.pointcloud import RayCache, check_camera
from planners.raytrace import bresenham, footprint_cells

AZIMUTH_BIN = np.deg2rad(0.25)  # rad, clearing rays are merged per bin of this width


class ObstacleLayer:
    """Boolean lethal grid (n, n) of a square window on the global cell lattice.

    The lattice is anchored at `lattice_origin` (the static map's cell (0, 0) corner);
    the window's cell (0, 0) is lattice cell `offset` = (row, col).
    """

    def __init__(self, cfg: CostmapConfig, lattice_origin: tuple[float, float]) -> None:
        self.cfg = cfg
        self.res = cfg.resolution
        self.n = int(round(cfg.rolling_window_size / cfg.resolution))
        self.lattice_origin = (float(lattice_origin[0]), float(lattice_origin[1]))
        self.grid = np.zeros((self.n, self.n), dtype=bool)
        self.offset = (0, 0)
        self._centred = False
        self._rays = RayCache()
        self._geom: _RayGeometry | None = None

    @property
    def origin(self) -> tuple[float, float]:
        """World (x, y) of the window's lower-left corner."""
        return (self.lattice_origin[0] + self.offset[1] * self.res, self.lattice_origin[1] + self.offset[0] * self.res)

    def clear(self) -> None:
        """Forget every obstacle (Nav2 ClearEntireCostmap)."""
        self.grid[:] = False

    def recentre(self, x: float, y: float) -> None:
        """Move the window so (x, y) is at its centre, keeping the overlapping cells."""
        col = int(np.floor((x - self.lattice_origin[0]) / self.res)) - self.n // 2
        row = int(np.floor((y - self.lattice_origin[1]) / self.res)) - self.n // 2
        if self._centred and (row, col) == self.offset:
            return
        new = np.zeros_like(self.grid)
        if self._centred:
            dr, dc = row - self.offset[0], col - self.offset[1]
            if abs(dr) < self.n and abs(dc) < self.n:
                src = self.grid[max(dr, 0):self.n + min(dr, 0), max(dc, 0):self.n + min(dc, 0)]
                new[max(-dr, 0):self.n + min(-dr, 0), max(-dc, 0):self.n + min(-dc, 0)] = src
        self.grid, self.offset, self._centred = new, (row, col), True

    def update(self, depth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray) -> None:
        """Clear along every sampled ray, then mark the in-band returns.

        depth: (H, W) float metres, 0 / non-finite = no return; K (3, 3); T_world_cam (4, 4).
        The window must have been placed with `recentre` first.
        """
        check_camera(depth, K, T_world_cam)
        if not self._centred:
            raise RuntimeError("ObstacleLayer.update before recentre")
        cfg = self.cfg
        T = np.asarray(T_world_cam, dtype=np.float64)
        o = T[:3, 3]
        g = self._geometry(K, depth.shape, T[:3, :3])
        c, s = np.cos(g.yaw), np.sin(g.yaw)
        d = depth[::cfg.pixel_stride, ::cfg.pixel_stride].ravel().astype(np.float64)
        valid = np.isfinite(d) & (d > 0)
        win = np.array(self.origin)
        skip = None
        if not cfg.clear_out_of_band:  # rays to valid returns outside the band do not clear
            with np.errstate(invalid="ignore"):
                z_all = o[2] + d * g.rays[:, 2]
            skip = valid & ~((z_all >= cfg.min_obstacle_height) & (z_all <= cfg.max_obstacle_height))
        self._clear(o, g, d, valid, win, skip)
        dv = d[valid]
        z = o[2] + dv * g.rays[valid, 2]
        r2 = dv * dv * g.norm2[valid]
        keep = ((z >= cfg.min_obstacle_height) & (z <= cfg.max_obstacle_height)
                & (r2 < cfg.obstacle_max_range ** 2) & (r2 >= cfg.obstacle_min_range ** 2))
        rx, ry, dk = g.rays[valid, 0][keep], g.rays[valid, 1][keep], dv[keep]
        col = np.floor((o[0] + dk * (c * rx - s * ry) - win[0]) / self.res).astype(np.int64)
        row = np.floor((o[1] + dk * (s * rx + c * ry) - win[1]) / self.res).astype(np.int64)
        inside = (col >= 0) & (col < self.n) & (row >= 0) & (row < self.n)
        self.grid[row[inside], col[inside]] = True

    def _geometry(self, K: np.ndarray, shape: tuple[int, int], R: np.ndarray) -> "_RayGeometry":
        """Ray geometry in the yaw-free 'mount' frame, cached while K and the camera's
        tilt stay the same (a planar base only changes yaw)."""
        fwd = R[:2, 2] if np.hypot(R[0, 2], R[1, 2]) > 1e-6 else R[:2, 0]
        yaw = float(np.arctan2(fwd[1], fwd[0]))
        c, s = np.cos(yaw), np.sin(yaw)
        mount = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) @ R
        g = self._geom
        rays_cam = self._rays.get(K, shape, self.cfg.pixel_stride)
        if g is None or g.rays_cam is not rays_cam or not np.allclose(g.mount, mount, rtol=0.0, atol=1e-9):
            g = self._geom = _RayGeometry(rays_cam, mount, self.cfg.raytrace_max_range)
        g.yaw = yaw
        return g

    def clear_footprint(self, pose: tuple[float, float, float], length: float, width: float) -> None:
        """Free the window cells under the footprint at `pose` (Nav2 footprint clearing)."""
        rows, cols = footprint_cells(pose, length, width, self.origin, self.res, self.grid.shape)
        self.grid[rows, cols] = False

    def _clear(self, o: np.ndarray, g: "_RayGeometry", d: np.ndarray, valid: np.ndarray, win: np.ndarray,
               skip: np.ndarray | None = None) -> None:
        cfg, res = self.cfg, self.res
        if cfg.raytrace_max_range <= 0 or g.n_bins == 0:
            return
        with np.errstate(divide="ignore", invalid="ignore"):
            s_floor = np.where(g.rays[:, 2] < 0, -o[2] / g.rays[:, 2], np.inf)
            s_top = np.where(g.rays[:, 2] > 0, (cfg.max_obstacle_height - o[2]) / g.rays[:, 2], np.inf)
        s_geom = np.minimum(np.minimum(g.s_range, s_floor), s_top)
        s_ret = np.where(valid, d, np.inf)
        exclusive = s_ret <= s_geom  # the ray ends at its return: keep the end cell
        extent = np.maximum(np.minimum(s_ret, s_geom), 0.0) * g.h  # horizontal metres
        if not cfg.clear_missing_returns:
            extent[~valid] = 0.0
        if skip is not None:
            extent[skip] = 0.0
        # Along one azimuth the union of the 2D segments is the longest one: per bin
        # of AZIMUTH_BIN keep the longest extent (exclusive or not), along the bin's
        # mean direction (its rays are < 1.5 cm apart at 3 m).
        e = extent[g.order]
        ex = exclusive[g.order]
        m_ex = np.maximum.reduceat(np.where(ex, e, 0.0), g.starts)
        m_in = np.maximum.reduceat(np.where(ex, 0.0, e), g.starts)
        length = np.maximum(m_ex, m_in)
        use = length > 0
        length, excl, dirs = length[use], (m_ex > m_in)[use], g.dirs[use]
        c, s = np.cos(g.yaw), np.sin(g.yaw)
        dx, dy = c * dirs[:, 0] - s * dirs[:, 1], s * dirs[:, 0] + c * dirs[:, 1]
        start = (o[:2] - win) / res
        delta = np.stack([dx * length, dy * length], axis=1) / res
        end_cell = np.floor(start + delta).astype(np.int64)
        steps = np.ceil(np.max(np.abs(delta), axis=1)).astype(np.int64) + 1
        k = np.arange(int(steps.max()) + 1 if steps.size else 1)
        t = k[None, :] / steps[:, None]
        ok = k[None, :] <= steps[:, None]
        cols = np.floor(start[0] + t * delta[:, :1]).astype(np.int64)  # (U, L)
        rows = np.floor(start[1] + t * delta[:, 1:]).astype(np.int64)
        at_end = (cols == end_cell[:, :1]) & (rows == end_cell[:, 1:])
        ok &= ~(at_end & excl[:, None])
        ok &= (cols >= 0) & (cols < self.n) & (rows >= 0) & (rows < self.n)
        self.grid[rows[ok], cols[ok]] = False


class Nav2ObstacleLayer:
    """nav2_costmap_2d ObstacleLayer on a fixed (ny, nx) grid with lower-left corner `origin`:
    a boolean lethal grid, cleared and marked by `Observation`s (planners/observation.py)."""

    def __init__(self, cfg: CostmapConfig, shape: tuple[int, int], origin: tuple[float, float]) -> None:
        self.cfg = cfg
        self.res = cfg.resolution
        self.origin = (float(origin[0]), float(origin[1]))
        self.grid = np.zeros(shape, dtype=bool)

    def clear(self) -> None:
        """Forget every obstacle (ClearEntireCostmap)."""
        self.grid[:] = False

    def update(self, obs: Observation) -> None:
        """raytraceFreespace for every clearing point, then mark (updateBounds order)."""
        ny, nx = self.grid.shape
        x0, y0 = self.origin
        ox, oy = float(obs.origin[0]), float(obs.origin[1])
        start = (math.floor((ox - x0) / self.res), math.floor((oy - y0) / self.res))
        if 0 <= start[0] < nx and 0 <= start[1] < ny and len(obs.clear):
            ends = self._clip_to_map(ox, oy, obs.clear[:, 0].copy(), obs.clear[:, 1].copy())
            max_cells = max(0.0, math.ceil(self.cfg.raytrace_max_range / self.res))  # cellDistance
            cells, _ = bresenham(np.array(start), ends, max_cells)
            self.grid[cells[:, 1], cells[:, 0]] = False
        col = np.floor((obs.mark[:, 0] - x0) / self.res).astype(np.int64)
        row = np.floor((obs.mark[:, 1] - y0) / self.res).astype(np.int64)
        inside = (col >= 0) & (col < nx) & (row >= 0) & (row < ny)
        self.grid[row[inside], col[inside]] = True

    def clear_footprint(self, pose: tuple[float, float, float], length: float, width: float) -> None:
        """Free the cells under the footprint at `pose` (updateCosts' setConvexPolygonCost)."""
        rows, cols = footprint_cells(pose, length, width, self.origin, self.res, self.grid.shape)
        self.grid[rows, cols] = False

    def _clip_to_map(self, ox: float, oy: float, wx: np.ndarray, wy: np.ndarray) -> np.ndarray:
        """Unique end cells (U, 2) = (col, row) of the rays, each clipped to the map as
        ObstacleLayer::raytraceFreespace does (points that still fall outside are dropped).
        Lines from one start to one end cell visit the same cells, so duplicates go."""
        ny, nx = self.grid.shape
        x0, y0 = self.origin
        x1, y1 = x0 + nx * self.res, y0 + ny * self.res
        a, b = wx - ox, wy - oy
        with np.errstate(divide="ignore", invalid="ignore"):
            m = wx < x0
            wy = np.where(m, oy + b * (x0 - ox) / a, wy)
            wx = np.where(m, x0, wx)
            m = wy < y0
            wx = np.where(m, ox + a * (y0 - oy) / b, wx)
            wy = np.where(m, y0, wy)
            m = wx > x1
            wy = np.where(m, oy + b * (x1 - ox) / a, wy)
            wx = np.where(m, x1 - 0.001, wx)
            m = wy > y1
            wx = np.where(m, ox + a * (y1 - oy) / b, wx)
            wy = np.where(m, y1 - 0.001, wy)
        ok = (wx >= x0) & (wy >= y0)
        col = ((wx[ok] - x0) / self.res).astype(np.int64)  # (int) truncation, as worldToMap
        row = ((wy[ok] - y0) / self.res).astype(np.int64)
        keep = (col < nx) & (row < ny)
        flat = np.unique(row[keep] * nx + col[keep])
        return np.stack([flat % nx, flat // nx], axis=1)


class _RayGeometry:
    """Per-ray quantities in the mount frame (world axes with the camera yaw removed)."""

    def __init__(self, rays_cam: np.ndarray, mount: np.ndarray, raytrace_max_range: float) -> None:
        self.rays_cam, self.mount, self.yaw = rays_cam, mount, 0.0
        self.rays = rays_cam @ mount.T  # (N, 3) per unit depth
        self.norm2 = np.sum(self.rays ** 2, axis=1)
        self.h = np.hypot(self.rays[:, 0], self.rays[:, 1])
        with np.errstate(divide="ignore"):
            self.s_range = np.where(self.h > 1e-9, raytrace_max_range / self.h, 0.0)  # depth units
        b = np.floor(np.arctan2(self.rays[:, 1], self.rays[:, 0]) / AZIMUTH_BIN).astype(np.int64)
        self.order = np.argsort(b, kind="stable")
        bs = b[self.order]
        self.starts = np.flatnonzero(np.r_[True, bs[1:] != bs[:-1]]) if bs.size else np.zeros(0, np.int64)
        self.n_bins = int(self.starts.size)
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = self.rays[:, :2] / self.h[:, None]
        unit = np.nan_to_num(unit)[self.order]
        sums = np.add.reduceat(unit, self.starts, axis=0) if bs.size else np.zeros((0, 2))
        self.dirs = sums / np.maximum(np.hypot(sums[:, 0], sums[:, 1]), 1e-12)[:, None]
