"""Shared value types of the navigation stack (NamedTuples and Protocols, numpy only)."""

from __future__ import annotations

from typing import Literal, NamedTuple, Protocol

import numpy as np

from worlds.pose import Pose2D  # noqa: F401  (the one pose type; planners' public name)

# Nav2 cost values (nav2_costmap_2d/cost_values.hpp).
FREE_SPACE = 0
MAX_NON_OBSTACLE = 252
INSCRIBED_INFLATED_OBSTACLE = 253
LETHAL_OBSTACLE = 254
NO_INFORMATION = 255

Status = Literal["running", "succeeded", "failed"]


class Command(NamedTuple):
    """Velocity command in the robot frame: vx forward (m/s), wz yaw rate (rad/s)."""

    vx: float
    wz: float


class Obs(NamedTuple):
    """What a depth source sees in one frame.

    rgb: (H, W, 3) uint8; sensor_depth: (H, W) float32 metres, 0.0 = no return;
    gt_depth: (H, W) float32 metres, +inf = no surface; K: (3, 3) intrinsics in pixels.
    Either depth may be None when not available.
    """

    rgb: np.ndarray | None
    sensor_depth: np.ndarray | None
    gt_depth: np.ndarray | None
    K: np.ndarray


class OccupancyMap(Protocol):
    """A known 2D map: `occupied[i, j]` is the cell with lower-left corner
    (origin[0] + j * resolution, origin[1] + i * resolution); rows along +y.
    `worlds.StaticMap` and `GridMap` both satisfy it."""

    occupied: np.ndarray
    origin: tuple[float, float]
    resolution: float


class GridMap(NamedTuple):
    """A plain occupancy map (see OccupancyMap): (ny, nx) bool, metres."""

    occupied: np.ndarray
    origin: tuple[float, float]
    resolution: float = 0.05


class NavDebug(NamedTuple):
    """Snapshot for visualisation: combined costmap (ny, nx) uint8 with its origin and
    resolution, the current path (N, 2) world metres (may be empty), the rolling
    obstacle window's bounds (xmin, ymin, xmax, ymax), status and active behaviour."""

    costs: np.ndarray
    origin: tuple[float, float]
    resolution: float
    path: np.ndarray
    window: tuple[float, float, float, float]
    status: Status
    behaviour: str
    recoveries: int
