"""What a generator returns: the compiled world plus everything derived from it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import mujoco
import numpy as np

from worlds.pose import Pose2D


class Region(NamedTuple):
    """Axis-aligned rectangle on the floor, metres."""

    xmin: float
    xmax: float
    ymin: float
    ymax: float


@dataclass(frozen=True)
class StaticMap:
    """Known static map: 2D occupancy of opaque static geometry (transparent left out).

    `occupied[i, j]` is the cell whose lower-left corner is
    `(origin[0] + j * resolution, origin[1] + i * resolution)`; rows run along +y.
    """

    occupied: np.ndarray  # (ny, nx) bool
    origin: tuple[float, float]
    resolution: float = 0.05

    def world_to_cell(self, x, y):
        """Cell indices (row, col) of world points; may fall outside the grid."""
        col = np.floor((np.asarray(x) - self.origin[0]) / self.resolution).astype(int)
        row = np.floor((np.asarray(y) - self.origin[1]) / self.resolution).astype(int)
        return row, col


@dataclass(frozen=True)
class World:
    """A compiled world.

    Every geom carries one optical class (`worlds.optics.geom_classes(model)`),
    a name `"<element>/<part>"`, and collides. Every world has a camera named
    `view` on the world body; renderers move it to the requested pose.
    Study scenes fill `start`, `goal` and their regions; other worlds leave them None.
    """

    name: str
    seed: int
    spec: mujoco.MjSpec
    model: mujoco.MjModel
    xml: str
    static_map: StaticMap
    views: tuple[np.ndarray, ...]  # candidate camera poses T_world_cam (4x4, OpenCV axes)
    start: Pose2D | None = None
    goal: tuple[float, float] | None = None
    start_region: Region | None = None
    goal_region: Region | None = None
    params: dict = field(default_factory=dict)  # the randomised values, JSON-serialisable
