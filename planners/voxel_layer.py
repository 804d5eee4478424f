"""Nav2's VoxelLayer on a rolling window (nav2_costmap_2d VoxelLayer + nav2_voxel_grid).

State per column of the (n, n) window: `z_voxels` voxels, each free, unknown or marked
(the voxel grid starts unknown), and the layer's 2D cost (FREE, LETHAL or
NO_INFORMATION; FREE at start, track_unknown_space off). Per update, as updateBounds:
1. clear: each clearing point is pulled 2 cells towards the sensor, clipped to the
   grid (z to [origin_z, top - 1 cm]), and the 3D Bresenham line from the sensor's
   voxel to it (cut at raytrace_max_range) frees every voxel it visits; a visited
   column then gets 2D cost FREE if at most `mark_threshold` of its voxels stay marked
   and at most `unknown_threshold + 16 - z_voxels` stay unknown, NO_INFORMATION if
   only the first holds, and keeps its cost otherwise (ClearVoxelInMap);
2. mark: every marking point's voxel (points below origin_z mark the bottom voxel,
   points above the grid nothing) becomes marked; its column turns LETHAL once more
   than `mark_threshold` of its voxels are marked (markVoxelInMap);
3. footprint clearing sets the footprint's 2D cells FREE (the voxels stay).
Lines from one start voxel to one end voxel with the same length cut visit the same
voxels, so rays are traced once per distinct (end voxel, length).
"""

from __future__ import annotations

import math

import numpy as np

from planners.config import CostmapConfig, LocalCostmapConfig
from planners.observation import Observation
from planners.raytrace import bresenham, footprint_cells, line_steps
from planners.types import FREE_SPACE, LETHAL_OBSTACLE, NO_INFORMATION

VOXEL_BITS = 16  # a Nav2 column is 16 voxels wide; unused bits count as unknown


class VoxelLayer:
    """Rolling (n, n) window of `z_voxels`-voxel columns on the global cell lattice anchored
    at `lattice_origin`; `costs` (n, n) uint8 is the layer's 2D grid (rows along +y)."""

    def __init__(self, cfg: CostmapConfig, local: LocalCostmapConfig, lattice_origin: tuple[float, float]) -> None:
        self.cfg, self.local = cfg, local
        self.res = cfg.resolution
        self.n = int(round(local.rolling_window_size / cfg.resolution))
        self.nz = local.z_voxels
        self.lattice_origin = (float(lattice_origin[0]), float(lattice_origin[1]))
        self.unknown_threshold = local.unknown_threshold + (VOXEL_BITS - local.z_voxels)
        self.offset = (0, 0)
        self._centred = False
        self.clear()

    @property
    def origin(self) -> tuple[float, float]:
        """World (x, y) of the window's lower-left corner."""
        return (self.lattice_origin[0] + self.offset[1] * self.res, self.lattice_origin[1] + self.offset[0] * self.res)

    @property
    def lethal(self) -> np.ndarray:
        """(n, n) bool: the layer's LETHAL cells."""
        return self.costs == LETHAL_OBSTACLE

    def clear(self) -> None:
        """Every voxel unknown, every cell FREE (VoxelLayer::reset)."""
        self.marked = np.zeros((self.n, self.n, self.nz), dtype=bool)
        self.unknown = np.ones((self.n, self.n, self.nz), dtype=bool)
        self.costs = np.full((self.n, self.n), FREE_SPACE, dtype=np.uint8)

    def recentre(self, x: float, y: float) -> None:
        """Move the window so (x, y) is at its centre, keeping the overlapping columns."""
        col = int(np.floor((x - self.lattice_origin[0]) / self.res)) - self.n // 2
        row = int(np.floor((y - self.lattice_origin[1]) / self.res)) - self.n // 2
        if self._centred and (row, col) == self.offset:
            return
        if self._centred:
            dr, dc = row - self.offset[0], col - self.offset[1]
            self.marked = _shift(self.marked, dr, dc, False)
            self.unknown = _shift(self.unknown, dr, dc, True)
            self.costs = _shift(self.costs, dr, dc, FREE_SPACE)
        self.offset, self._centred = (row, col), True

    def update(self, obs: Observation) -> None:
        """Clear, then mark with one observation (the window must have been placed)."""
        if not self._centred:
            raise RuntimeError("VoxelLayer.update before recentre")
        self._clear(obs)
        self._mark(obs.mark)

    def clear_footprint(self, pose: tuple[float, float, float], length: float, width: float) -> None:
        """2D cells under the footprint at `pose` become FREE."""
        rows, cols = footprint_cells(pose, length, width, self.origin, self.res, self.costs.shape)
        self.costs[rows, cols] = FREE_SPACE

    # ------------------------------------------------------------------ internals

    def _to_grid(self, p: np.ndarray) -> np.ndarray:
        """World (..., 3) -> float grid coordinates (col, row, level)."""
        x0, y0 = self.origin
        return np.stack([(p[..., 0] - x0) / self.res, (p[..., 1] - y0) / self.res,
                         (p[..., 2] - self.local.origin_z) / self.local.z_resolution], axis=-1)

    def _inside(self, g: np.ndarray) -> np.ndarray:
        return np.all(g >= 0, axis=-1) & (g[..., 0] < self.n) & (g[..., 1] < self.n) & (g[..., 2] < self.nz)

    def _clear(self, obs: Observation) -> None:
        o = np.asarray(obs.origin, dtype=np.float64)
        sensor = self._to_grid(o)
        if not self._inside(sensor) or len(obs.clear) == 0:
            return
        v = obs.clear - o
        dist = np.linalg.norm(v, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            v = v * np.clip((dist - 2 * self.res) / dist, 0.0, 1.0)[:, None]
            t = np.ones(len(v))
            wp = o + v
            x0, y0 = self.origin
            x1, y1 = x0 + self.n * self.res, y0 + self.n * self.res
            z0 = self.local.origin_z
            z1 = z0 + self.nz * self.local.z_resolution
            high, low = wp[:, 2] > z1, wp[:, 2] < z0
            t = np.where(high, np.maximum(0.0, np.minimum(t, (z1 - 0.01 - o[2]) / v[:, 2])), t)
            t = np.where(~high & low, np.minimum(t, (z0 - o[2]) / v[:, 2]), t)
            outside = high | low
            for m, lim, k in ((wp[:, 0] < x0, x0, 0), (wp[:, 1] < y0, y0, 1), (wp[:, 0] > x1, x1, 0),
                              (wp[:, 1] > y1, y1, 1)):
                t = np.where(m, np.minimum(t, (lim - o[k]) / v[:, k]), t)
                outside |= m
            t = np.where(outside & (t > 0), t - 1e-5, np.where(outside & (t < 0), t + 1e-5, t))
            end = self._to_grid(o + v * t[:, None])
        end = end[self._inside(end)]
        if len(end) == 0:
            return
        # 3D length in grid units (x, y in cells, z in voxels) and the cut, as VoxelGrid::raytraceLine
        length = np.linalg.norm(end - sensor, axis=1)
        max_cells = max(0.0, math.ceil(self.cfg.raytrace_max_range / self.res))
        end_cell = end.astype(np.int64)
        start = sensor.astype(np.int64)
        steps = line_steps(start, end_cell, max_cells, length)
        span = int(steps.max()) + 1
        key = np.unique(((end_cell[:, 1] * self.n + end_cell[:, 0]) * self.nz + end_cell[:, 2]) * span + steps)
        steps, cell = key % span, key // span
        ends = np.stack([cell // self.nz % self.n, cell // self.nz // self.n, cell % self.nz], axis=1)
        cells, _ = bresenham(start, ends, steps=steps)
        col, row, lev = cells[:, 0], cells[:, 1], cells[:, 2]
        self.marked[row, col, lev] = False
        self.unknown[row, col, lev] = False
        flat = np.unique(row * self.n + col)
        r, c = flat // self.n, flat % self.n
        few_marked = self.marked[r, c].sum(axis=1) <= self.local.mark_threshold
        few_unknown = self.unknown[r, c].sum(axis=1) + (VOXEL_BITS - self.nz) <= self.unknown_threshold
        self.costs[r[few_marked], c[few_marked]] = np.where(few_unknown[few_marked], FREE_SPACE, NO_INFORMATION)

    def _mark(self, pts: np.ndarray) -> None:
        if len(pts) == 0:
            return
        g = self._to_grid(pts)
        g[:, 2] = np.maximum(g[:, 2], 0.0)  # below origin_z: the bottom voxel
        g = g[self._inside(g)].astype(np.int64)
        if len(g) == 0:
            return
        col, row, lev = g[:, 0], g[:, 1], g[:, 2]
        self.marked[row, col, lev] = True
        self.unknown[row, col, lev] = False
        flat = np.unique(row * self.n + col)
        r, c = flat // self.n, flat % self.n
        hit = self.marked[r, c].sum(axis=1) > self.local.mark_threshold
        self.costs[r[hit], c[hit]] = LETHAL_OBSTACLE


def _shift(a: np.ndarray, dr: int, dc: int, fill) -> np.ndarray:
    """`a` moved by (-dr, -dc) cells along its first two axes, vacated cells `fill`."""
    n = a.shape[0]
    out = np.full_like(a, fill)
    if abs(dr) < n and abs(dc) < n:
        out[max(-dr, 0):n + min(-dr, 0), max(-dc, 0):n + min(-dc, 0)] = \
            a[max(dr, 0):n + min(dr, 0), max(dc, 0):n + min(dc, 0)]
    return out
