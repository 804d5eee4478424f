"""The reward: progress toward the goal minus a collision penalty minus a time penalty
(plus a bonus on success), each term reported separately.

Progress is the decrease of a distance-to-goal potential. The geodesic potential is the
shortest-path distance around every obstacle of the true map (glass included), kept
`clearance` away from them, as Habitat's PointNav reward uses the geodesic distance: it
rewards going around a glass pane rather than into it. The policy never observes it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy import ndimage
from skimage.graph import MCP_Geometric

from worlds.static_map import footprint_map


class RewardTerms(NamedTuple):
    """One step's reward terms; `total` is their sum."""

    progress: float
    collision: float
    time: float
    goal: float

    @property
    def total(self) -> float:
        return self.progress + self.collision + self.time + self.goal

    def as_info(self) -> dict[str, float]:
        return {f"reward_{k}": float(v) for k, v in self._asdict().items()}


def geodesic_field(occupied: np.ndarray, resolution: float, goal_cell: tuple[int, int],
                   clearance: float) -> np.ndarray:
    """(ny, nx) float64 metres: 8-connected shortest-path length from every cell to the goal
    cell, through cells more than `clearance` metres from an occupied cell.

    A cell the paths do not reach (inside the clearance band, or walled off) takes the
    value of the nearest reached cell plus the straight distance to it, so a robot
    grazing a wall still sees a smooth potential.
    """
    free = ndimage.distance_transform_edt(~occupied) * resolution > clearance
    cost = np.where(free, 1.0, np.inf)
    cost[goal_cell] = 1.0  # the goal may sit inside the band of a wall
    cum, _ = MCP_Geometric(cost, fully_connected=True).find_costs([goal_cell])
    field = np.asarray(cum, dtype=np.float64) * resolution
    finite = np.isfinite(field)
    if not finite.any():
        return field
    dist, (ri, ci) = ndimage.distance_transform_edt(~finite, return_indices=True)
    return np.where(finite, field, field[ri, ci] + dist * resolution)


class Potential:
    """Distance to the goal (m) at a world point: geodesic (bilinear in the field) or Euclidean."""

    def __init__(self, kind: str, goal: tuple[float, float], occupied: np.ndarray | None = None,
                 origin: tuple[float, float] = (0.0, 0.0), resolution: float = 0.05, clearance: float = 0.0):
        self.kind, self.goal = kind, (float(goal[0]), float(goal[1]))
        self.field = None
        if kind == "geodesic":
            self.origin, self.resolution = (float(origin[0]), float(origin[1])), float(resolution)
            goal_cell = (int((goal[1] - origin[1]) / resolution), int((goal[0] - origin[0]) / resolution))
            self.field = geodesic_field(occupied, resolution, goal_cell, clearance)

    def __call__(self, x: float, y: float) -> float:
        euclid = math.hypot(self.goal[0] - x, self.goal[1] - y)
        if self.field is None:
            return euclid
        ny, nx = self.field.shape
        # cell centres sit at origin + (index + 0.5) * resolution
        u = min(max((x - self.origin[0]) / self.resolution - 0.5, 0.0), nx - 1.0)
        v = min(max((y - self.origin[1]) / self.resolution - 0.5, 0.0), ny - 1.0)
        c0, r0 = min(int(u), nx - 2), min(int(v), ny - 2)
        fu, fv = u - c0, v - r0
        f = self.field[r0:r0 + 2, c0:c0 + 2]
        value = ((1 - fv) * ((1 - fu) * f[0, 0] + fu * f[0, 1]) + fv * ((1 - fu) * f[1, 0] + fu * f[1, 1]))
        return float(value) if math.isfinite(value) else euclid


def episode_potential(kind: str, episode, clearance: float) -> Potential:
    """The potential of an Episode's world on its truth footprint map (every optical class,
    the map of the study's SPL), keeping `clearance` metres from obstacles (the robot's
    circumscribed radius: paths that a 0.7 m long base can turn on)."""
    if kind == "euclidean":
        return Potential(kind, episode.world.goal)

    truth = footprint_map(episode.world.model)
    return Potential(kind, episode.world.goal, truth.occupied, truth.origin, truth.resolution, clearance)
