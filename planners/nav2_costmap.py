"""Nav2's two costmaps: a rolling local costmap (VoxelLayer + inflation) for the controller
and a persistent global costmap (static + ObstacleLayer + inflation) for the planner.

`Nav2Costmaps` has the interface of the legacy `LayeredCostmap` (update, clear, grid,
window_bounds, static, origin, resolution) plus `controller_grid`, `clear_local` and
`clear_global`. Each costmap updates at its own `update_frequency` (sim time `t`; without
`t` every call updates both) from the latest frame it has not used yet; one frame becomes
one `Observation` shared by both (planners/observation.py). Footprint clearing runs on
every update of a costmap, as updateCosts does.
"""

from __future__ import annotations

import math

import numpy as np

from planners.config import NavConfig
from planners.costmap import CostGrid, CostmapBase, distance_to_lethal
from planners.obstacle_layer import Nav2ObstacleLayer
from planners.observation import Observation, make_observation
from planners.pointcloud import RayCache
from planners.types import OccupancyMap
from planners.voxel_layer import VoxelLayer


class _Cadence:
    """Due every 1 / frequency seconds of sim time (0 Hz or t None: always)."""

    def __init__(self, frequency: float) -> None:
        self.period = 1.0 / frequency if frequency > 0 else 0.0
        self.last = -math.inf
        self.frame = -1  # id of the last frame used

    def due(self, t: float | None) -> bool:
        if t is None or t - self.last >= self.period - 1e-9:
            self.last = -math.inf if t is None else t
            return True
        return False


class Nav2Costmaps(CostmapBase):
    """The local and global costmaps of one navigation on `static_map` (its lattice)."""

    def __init__(self, cfg: NavConfig, static_map: OccupancyMap) -> None:
        super().__init__(cfg, static_map)
        c = cfg.costmap
        self.obstacles = Nav2ObstacleLayer(c, self.static.shape, self.origin)
        self.voxels = VoxelLayer(c, cfg.local_costmap, self.origin)
        self._local_cadence = _Cadence(cfg.local_costmap.update_frequency)
        self._global_cadence = _Cadence(c.update_frequency)
        self._rays = RayCache()
        self._frame: tuple | None = None  # (id, depth, K, T_world_cam) of the latest frame
        self._obs: tuple[int, Observation] | None = None
        self._yaw = 0.0
        self._grid: CostGrid | None = None
        self._local_grid: CostGrid | None = None

    def update(self, robot_pose: tuple[float, ...], depth: np.ndarray | None = None, K: np.ndarray | None = None,
               T_world_cam: np.ndarray | None = None, t: float | None = None) -> None:
        """Take a frame (depth (H, W) float32 metres, K, T_world_cam) if given and update the
        costmaps that are due at sim time `t`. robot_pose: (x, y) or (x, y, yaw); without a
        yaw the footprint is placed along the camera's heading (else the last yaw)."""
        if depth is not None:
            if K is None or T_world_cam is None:
                raise ValueError("Nav2Costmaps.update: depth given without K and T_world_cam")
            fid = self._frame[0] + 1 if self._frame else 0
            self._frame = (fid, depth, K, T_world_cam)
        x, y = float(robot_pose[0]), float(robot_pose[1])
        if len(robot_pose) > 2:
            self._yaw = float(robot_pose[2])
        elif T_world_cam is not None:
            fwd = np.asarray(T_world_cam, dtype=np.float64)[:2, 2]
            self._yaw = math.atan2(fwd[1], fwd[0]) if np.hypot(*fwd) > 1e-6 else self._yaw
        pose = (x, y, self._yaw)
        if self._local_cadence.due(t):
            self.voxels.recentre(x, y)
            obs = self._take(self._local_cadence)
            if obs is not None:
                self.voxels.update(obs)
            self._clear_footprint(self.voxels, pose)
            self._local_grid = None
        if self._global_cadence.due(t):
            obs = self._take(self._global_cadence)
            if obs is not None:
                self.obstacles.update(obs)
            self._clear_footprint(self.obstacles, pose)
            self._grid = None

    def clear(self) -> None:
        """Reset both obstacle layers (the static layer stays)."""
        self.clear_local()
        self.clear_global()

    def clear_local(self) -> None:
        """ClearEntireCostmap on the local costmap."""
        self.voxels.clear()
        self._local_grid = None

    def clear_global(self) -> None:
        """ClearEntireCostmap on the global costmap."""
        self.obstacles.clear()
        self._grid = None

    def window_bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the local window, metres."""
        return self._window_bounds(self.voxels)

    @property
    def grid(self) -> CostGrid:
        """The global costmap (static map extent), inflated: the planner's."""
        if self._grid is None:
            dist = distance_to_lethal(self.static | self.obstacles.grid)
            self._grid = CostGrid(self._inflate(dist), self.origin, self.resolution)
        return self._grid

    @property
    def controller_grid(self) -> CostGrid:
        """The local costmap (the rolling window), inflated: the controller's."""
        if self._local_grid is None:
            dist = distance_to_lethal(self.voxels.lethal)
            self._local_grid = CostGrid(self._inflate(dist), self.voxels.origin, self.resolution)
        return self._local_grid

    def debug_grid(self) -> CostGrid:
        """The global costmap with the local window's costs laid over it (max), for display."""
        g, loc = self.grid, self.controller_grid
        costs = g.costs.copy()
        r0, c0 = self.voxels.offset
        n = self.voxels.n
        ny, nx = costs.shape
        rs, cs, re, ce = max(r0, 0), max(c0, 0), min(r0 + n, ny), min(c0 + n, nx)
        if rs < re and cs < ce:
            np.maximum(costs[rs:re, cs:ce], loc.costs[rs - r0:re - r0, cs - c0:ce - c0], out=costs[rs:re, cs:ce])
        return CostGrid(costs, g.origin, g.resolution)

    # ------------------------------------------------------------------ internals

    def _take(self, cadence: _Cadence) -> Observation | None:
        """The latest frame's observation if `cadence`'s costmap has not used it yet."""
        if self._frame is None or self._frame[0] == cadence.frame:
            return None
        fid, depth, K, T = self._frame
        cadence.frame = fid
        if self._obs is None or self._obs[0] != fid:
            self._obs = (fid, make_observation(depth, K, T, self.cfg.costmap, self._rays))
        return self._obs[1]

    def _clear_footprint(self, layer, pose: tuple[float, float, float]) -> None:
        if self.cfg.costmap.footprint_clearing_enabled:
            r = self.cfg.robot
            layer.clear_footprint(pose, r.footprint_length, r.footprint_width)
