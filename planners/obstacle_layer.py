"""Obstacle layer of a rolling window: marking from depth points and ray-trace clearing.

Per update (Nav2 ObstacleLayer semantics, all vectorised):
1. clear: every sampled pixel ray clears the cells along its floor projection from
   the sensor to its end, the end being the nearest of: the return (end cell kept,
   as Nav2's raytraceLine), `raytrace_max_range` horizontally, where the ray meets
   the floor (z = 0 in the world), or where it leaves the top of the obstacle band
   (`max_obstacle_height`). Rays with no return (0.0 / non-finite) clear too when
   `clear_missing_returns` is set, so a glass pane that leaks the background or
   returns nothing gets its cells cleared - faithfully, as a real stack would.
2. mark: returns with min_obstacle_height <= z <= max_obstacle_height and 3D range
   in [obstacle_min_range, obstacle_max_range) become lethal. Marks win over clears.

Rays sharing an end cell draw the same line, so they are traced once (to that
cell's centre); this is exact at cell level and keeps an update at ~ms scale.
"""

from __future__ import annotations

import numpy as np

from planners.config import CostmapConfig
from planners.pointcloud import RayCache, check_camera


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
        cfg, s = self.cfg, self.cfg.pixel_stride
        T = np.asarray(T_world_cam, dtype=np.float64)
        o = T[:3, 3]
        rays = self._rays.get(K, depth.shape, s) @ T[:3, :3].T  # (N, 3) world, per unit depth
        d = depth[::s, ::s].ravel().astype(np.float64)
        valid = np.isfinite(d) & (d > 0)
        win = np.array(self.origin)
        self._clear(o, rays, d, valid, win)
        p = o + d[valid, None] * rays[valid]
        z = p[:, 2]
        r2 = np.sum((p - o) ** 2, axis=1)
        keep = ((z >= cfg.min_obstacle_height) & (z <= cfg.max_obstacle_height)
                & (r2 < cfg.obstacle_max_range ** 2) & (r2 >= cfg.obstacle_min_range ** 2))
        cells = np.floor((p[keep, :2] - win) / self.res).astype(np.int64)
        inside = np.all((cells >= 0) & (cells < self.n), axis=1)
        self.grid[cells[inside, 1], cells[inside, 0]] = True

    def _clear(self, o: np.ndarray, rays: np.ndarray, d: np.ndarray, valid: np.ndarray, win: np.ndarray) -> None:
        cfg, res = self.cfg, self.res
        if cfg.raytrace_max_range <= 0:
            return
        use = valid if not cfg.clear_missing_returns else np.ones_like(valid)
        rays, d, valid = rays[use], d[use], valid[use]
        h = np.hypot(rays[:, 0], rays[:, 1])
        w = rays[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            s_range = np.where(h > 1e-9, cfg.raytrace_max_range / h, 0.0)
            s_floor = np.where(w < 0, -o[2] / w, np.inf)
            s_top = np.where(w > 0, (cfg.max_obstacle_height - o[2]) / w, np.inf)
        s_geom = np.minimum(np.minimum(s_range, s_floor), s_top)
        s_ret = np.where(valid, d, np.inf)
        exclusive = s_ret <= s_geom  # the ray ends at its return: keep the end cell
        s_end = np.maximum(np.minimum(s_ret, s_geom), 0.0)
        end = (o[:2] + s_end[:, None] * rays[:, :2] - win) / res  # window cell units
        end_cell = np.floor(end).astype(np.int64)
        big = 4 * self.n + 8
        key = ((end_cell[:, 1] + 2 * self.n) * big + (end_cell[:, 0] + 2 * self.n)) * 2 + exclusive
        key, first = np.unique(key, return_index=True)
        end_cell, exclusive = end_cell[first], exclusive[first]
        start = (o[:2] - win) / res
        target = end_cell + 0.5
        delta = target - start
        steps = np.ceil(np.max(np.abs(delta), axis=1)).astype(np.int64) + 1
        k = np.arange(int(steps.max()) + 1 if steps.size else 1)
        t = k[None, :] / steps[:, None]
        ok = k[None, :] <= steps[:, None]
        pts = np.floor(start + t[..., None] * delta[:, None, :]).astype(np.int64)  # (U, L, 2) col,row
        at_end = np.all(pts == end_cell[:, None, :], axis=2)
        ok &= ~(at_end & exclusive[:, None])
        ok &= np.all((pts >= 0) & (pts < self.n), axis=2)
        sel = pts[ok]
        self.grid[sel[:, 1], sel[:, 0]] = False
