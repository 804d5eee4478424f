"""Layered costmap: static layer (known map) + obstacle layer (rolling window) + inflation,
the legacy single costmap that feeds both planner and controller (Nav2's two costmaps
are in planners/nav2_costmap.py and share the cost grid and inflation law below).

The combined grid covers the static map's extent on its cell lattice; cells outside
it read as lethal. Costs follow Nav2 (0 free ... 252, 253 inscribed, 254 lethal).
Inflation is Nav2's law on the Euclidean cell distance d to the nearest lethal cell
(`scipy.ndimage.distance_transform_edt`): 254 at d = 0, 253 while d <= inscribed
radius, floor(252 * exp(-k (d - r_inscribed))) up to the inflation radius, else 0.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import distance_transform_edt

from planners.config import NavConfig
from planners.obstacle_layer import ObstacleLayer
from planners.types import INSCRIBED_INFLATED_OBSTACLE, LETHAL_OBSTACLE, OccupancyMap


class CostGrid:
    """A uint8 cost grid (ny, nx); cell (i, j) has lower-left corner
    (origin[0] + j * resolution, origin[1] + i * resolution)."""

    def __init__(self, costs: np.ndarray, origin: tuple[float, float], resolution: float) -> None:
        self.costs = costs
        self.origin = (float(origin[0]), float(origin[1]))
        self.resolution = float(resolution)

    @property
    def shape(self) -> tuple[int, int]:
        return self.costs.shape

    def world_to_cell(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) int arrays of world points (may fall outside the grid)."""
        col = np.floor((np.asarray(x, dtype=np.float64) - self.origin[0]) / self.resolution).astype(np.int64)
        row = np.floor((np.asarray(y, dtype=np.float64) - self.origin[1]) / self.resolution).astype(np.int64)
        return row, col

    def cell_to_world(self, row, col) -> tuple[np.ndarray, np.ndarray]:
        """World (x, y) of cell centres."""
        x = self.origin[0] + (np.asarray(col, dtype=np.float64) + 0.5) * self.resolution
        y = self.origin[1] + (np.asarray(row, dtype=np.float64) + 0.5) * self.resolution
        return x, y

    def cost_at(self, x, y) -> np.ndarray:
        """uint8 costs at world points; LETHAL outside the grid."""
        row, col = self.world_to_cell(x, y)
        ny, nx = self.costs.shape
        inside = (row >= 0) & (row < ny) & (col >= 0) & (col < nx)
        out = np.full(np.shape(row), LETHAL_OBSTACLE, dtype=np.uint8)
        out[inside] = self.costs[row[inside], col[inside]]
        return out


def inflation_cost(distance_cells: np.ndarray, resolution: float, inscribed_radius: float,
                   inflation_radius: float, cost_scaling_factor: float) -> np.ndarray:
    """Nav2 InflationLayer::computeCost on cell distances (any shape) -> uint8 costs."""
    d = np.asarray(distance_cells, dtype=np.float64)
    dm = d * resolution
    with np.errstate(over="ignore", invalid="ignore"):
        decay = np.floor((INSCRIBED_INFLATED_OBSTACLE - 1) * np.exp(-cost_scaling_factor * (dm - inscribed_radius)))
    cell_radius = max(0.0, math.ceil(inflation_radius / resolution - 1e-9))  # Nav2 cellDistance
    cost = np.where(d <= cell_radius, decay, 0.0)
    cost = np.where(dm <= inscribed_radius, INSCRIBED_INFLATED_OBSTACLE, cost)
    cost = np.where(d == 0, LETHAL_OBSTACLE, cost)
    return cost.astype(np.uint8)


def distance_to_lethal(lethal: np.ndarray) -> np.ndarray:
    """Euclidean distance (cells, float64) from every cell to the nearest True cell; inf if none."""
    if not lethal.any():
        return np.full(lethal.shape, np.inf)
    return distance_transform_edt(~lethal)


def inflate(lethal: np.ndarray, resolution: float, inscribed_radius: float, inflation_radius: float,
            cost_scaling_factor: float) -> np.ndarray:
    """uint8 cost grid of a boolean lethal grid under Nav2's inflation law."""
    return inflation_cost(distance_to_lethal(lethal), resolution, inscribed_radius, inflation_radius,
                          cost_scaling_factor)


def check_map(static_map: OccupancyMap, resolution: float) -> np.ndarray:
    """The map's occupancy as a (ny, nx) bool array; ValueError if it does not fit."""
    occ = np.asarray(getattr(static_map, "occupied", None))
    if occ.ndim != 2 or occ.size == 0:
        raise ValueError(f"static_map.occupied: expected a non-empty (ny, nx) bool array, got shape {occ.shape}")
    if occ.dtype != bool:
        raise ValueError(f"static_map.occupied: expected dtype bool, got {occ.dtype}")
    if not math.isclose(float(static_map.resolution), resolution, rel_tol=1e-9):
        raise ValueError(f"static_map.resolution: {static_map.resolution} differs from CostmapConfig.resolution "
                         f"{resolution}; build the map at the costmap resolution")
    if len(static_map.origin) != 2:
        raise ValueError(f"static_map.origin: expected (x0, y0), got {static_map.origin!r}")
    return occ


class CostmapBase:
    """What both costmaps (this legacy one, `Nav2Costmaps`) share: the stack's config, the
    static layer (the checked map, on whose lattice every grid lies), the inflation law and
    the bounds of a rolling window."""

    def __init__(self, cfg: NavConfig, static_map: OccupancyMap) -> None:
        self.cfg = cfg
        self.static = check_map(static_map, cfg.costmap.resolution).copy()
        self.origin = (float(static_map.origin[0]), float(static_map.origin[1]))
        self.resolution = cfg.costmap.resolution

    def _inflate(self, dist: np.ndarray) -> np.ndarray:
        """uint8 costs of cell distances to the nearest lethal cell, with this stack's radii."""
        c = self.cfg.costmap
        return inflation_cost(dist, c.resolution, self.cfg.robot.inscribed_radius, c.inflation_radius,
                              c.cost_scaling_factor)

    def _window_bounds(self, layer) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) metres of a square rolling layer (its `origin`, `n` cells a side)."""
        x0, y0 = layer.origin
        side = layer.n * self.resolution
        return (x0, y0, x0 + side, y0 + side)


class LayeredCostmap(CostmapBase):
    """Static + obstacle + inflation layers on the static map's extent."""

    def __init__(self, cfg: NavConfig, static_map: OccupancyMap) -> None:
        super().__init__(cfg, static_map)
        self._static_dist = distance_to_lethal(self.static)
        self.obstacles = ObstacleLayer(cfg.costmap, self.origin)
        self._grid: CostGrid | None = None

    def update(self, robot_pose: tuple[float, ...], depth: np.ndarray | None = None,
               K: np.ndarray | None = None, T_world_cam: np.ndarray | None = None, t: float | None = None) -> None:
        """Re-centre the obstacle window on the robot ((x, y) or (x, y, yaw)) and, given a
        depth image, mark/clear; every call is an update (`t` is accepted and unused).
        Footprint clearing, when enabled, needs the yaw."""
        self.obstacles.recentre(float(robot_pose[0]), float(robot_pose[1]))
        if depth is not None:
            if K is None or T_world_cam is None:
                raise ValueError("LayeredCostmap.update: depth given without K and T_world_cam")
            self.obstacles.update(depth, K, T_world_cam)
        if self.cfg.costmap.footprint_clearing_enabled and len(robot_pose) > 2:
            r = self.cfg.robot
            self.obstacles.clear_footprint(tuple(float(v) for v in robot_pose[:3]), r.footprint_length,
                                           r.footprint_width)
        self._grid = None

    def clear(self) -> None:
        """Reset the obstacle layer (the static layer stays)."""
        self.obstacles.clear()
        self._grid = None

    def clear_local(self) -> None:
        """The controller's costmap is this one: same as `clear`."""
        self.clear()

    def clear_global(self) -> None:
        """The planner's costmap is this one: same as `clear`."""
        self.clear()

    def window_bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the obstacle window, metres."""
        return self._window_bounds(self.obstacles)

    @property
    def grid(self) -> CostGrid:
        """The combined, inflated CostGrid (recomputed lazily after an update)."""
        if self._grid is None:
            self._grid = CostGrid(self._combine(), self.origin, self.resolution)
        return self._grid

    @property
    def controller_grid(self) -> CostGrid:
        """The controller's costmap: the same combined grid."""
        return self.grid

    def debug_grid(self) -> CostGrid:
        """The grid to display: the combined grid."""
        return self.grid

    def _combine(self) -> np.ndarray:
        dist = self._static_dist.copy()
        ob = self.obstacles
        if ob.grid.any():
            # pad so inflation reaches past the window edge
            pad = int(math.ceil(self.cfg.costmap.inflation_radius / self.resolution)) + 1
            wdist = distance_to_lethal(np.pad(ob.grid, pad))
            ny, nx = self.static.shape
            r0, c0 = ob.offset[0] - pad, ob.offset[1] - pad
            m = ob.n + 2 * pad
            rs, cs = max(r0, 0), max(c0, 0)
            re, ce = min(r0 + m, ny), min(c0 + m, nx)
            if rs < re and cs < ce:
                sub = wdist[rs - r0:re - r0, cs - c0:ce - c0]
                np.minimum(dist[rs:re, cs:ce], sub, out=dist[rs:re, cs:ce])
        return self._inflate(dist)
