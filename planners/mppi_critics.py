"""Critics of the sampling controller, after nav2_mppi_controller's critic plugins.

Each critic adds (B,) costs for B sampled trajectories of T points. Shapes (time-major,
float32): trajectories x, y, yaw (T, B) world metres / radians; state velocities vx, wz
(T, B) after the motion model's limits; the local path (N, 2). `CriticData` caches what several critics share:
the furthest path point the batch reaches and which path points are free.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planners.costmap import CostGrid
from planners.mppi_config import MPPIConfig
from planners.types import INSCRIBED_INFLATED_OBSTACLE, LETHAL_OBSTACLE, NO_INFORMATION


@dataclass
class CriticData:
    """What the critics see of one optimisation step (see module docstring for shapes)."""

    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    vx: np.ndarray
    wz: np.ndarray
    pose: np.ndarray  # (3,) robot x, y, yaw
    path: np.ndarray  # (N, 2) local path, N >= 1
    goal: np.ndarray  # (2,) the global path's end
    grid: CostGrid  # the local costmap
    model_dt: float
    fail: bool = False
    _furthest: int | None = field(default=None, repr=False)
    _valid: np.ndarray | None = field(default=None, repr=False)

    def goal_distance(self) -> float:
        return float(np.hypot(*(self.goal - self.pose[:2])))

    def furthest(self) -> int:
        """Index of the furthest path point that some trajectory's end is closest to."""
        if self._furthest is None:
            d2 = (self.x[-1][:, None] - self.path[None, :, 0]) ** 2 + (self.y[-1][:, None] - self.path[None, :, 1]) ** 2
            self._furthest = int(np.argmin(d2, axis=1).max())
        return self._furthest

    def valid(self) -> np.ndarray:
        """(N - 1,) bool: path points inside the local costmap below inscribed cost."""
        if self._valid is None:
            pts = self.path[:-1]
            row, col = self.grid.world_to_cell(pts[:, 0], pts[:, 1])
            ny, nx = self.grid.shape
            inside = (row >= 0) & (row < ny) & (col >= 0) & (col < nx)
            cost = np.full(len(pts), NO_INFORMATION, np.uint8)
            cost[inside] = self.grid.costs[row[inside], col[inside]]
            self._valid = inside & (cost < INSCRIBED_INFLATED_OBSTACLE)
        return self._valid


def constraint(d: CriticData, m: MPPIConfig, vx_min: float, vx_max: float) -> np.ndarray:
    """ConstraintCritic: time spent beyond the velocity limits."""
    out = np.maximum(d.vx - vx_max, 0.0) + np.maximum(vx_min - d.vx, 0.0)
    return m.constraint_weight * np.sum(out * d.model_dt, axis=0)


def cost(d: CriticData, m: MPPIConfig, footprint_cost, possible_collision_cost: float) -> np.ndarray:
    """CostCritic: collision_cost for a trajectory that collides (footprint check where the
    centre cost could mean contact), else the summed centre costs (critical_cost for
    near-collision points; none near the goal), scaled by cost_weight / 254 / points.
    Sets `d.fail` when every trajectory collides. `footprint_cost(poses (P, 3)) -> (P,)`."""
    step = m.cost_trajectory_point_step
    x, y, yaw = d.x[::step], d.y[::step], d.yaw[::step]
    row, col = d.grid.world_to_cell(x, y)
    ny, nx = d.grid.shape
    inside = (row >= 0) & (row < ny) & (col >= 0) & (col < nx)
    c = np.full(x.shape, float(NO_INFORMATION))
    c[inside] = d.grid.costs[row[inside], col[inside]]
    score = c.copy()
    if m.cost_consider_footprint:
        check = (c >= 1.0) & (c >= possible_collision_cost)
        if check.any():
            score[check] = footprint_cost(np.stack([x[check], y[check], yaw[check]], axis=1))
    collide = (score == LETHAL_OBSTACLE) | (score == NO_INFORMATION)  # the local costmap tracks no unknown
    if not m.cost_consider_footprint:
        collide |= score == INSCRIBED_INFLATED_OBSTACLE
    near_goal = d.goal_distance() < m.cost_near_goal_distance
    per_point = np.where(c >= m.cost_near_collision_cost, m.cost_critical_cost, 0.0 if near_goal else c)
    per_point[c < 1.0] = 0.0
    collided = collide.any(axis=0)
    total = np.where(collided, m.cost_collision_cost, per_point.sum(axis=0))
    d.fail = bool(collided.all())
    return total * (m.cost_weight / 254.0 / x.shape[0])


def goal(d: CriticData, m: MPPIConfig) -> np.ndarray:
    """GoalCritic: within threshold_to_consider, mean distance of the points to the goal."""
    if d.goal_distance() >= m.goal_threshold_to_consider:
        return 0.0
    return m.goal_weight * np.mean(np.hypot(d.x - d.goal[0], d.y - d.goal[1]), axis=0)


def path_align(d: CriticData, m: MPPIConfig) -> np.ndarray:
    """PathAlignCritic: mean distance of the strided points to the path point at the same
    arc length, skipped before the batch is `offset_from_furthest` points along the path
    or when too much of the path ahead is blocked."""
    seg = np.hypot(*np.diff(d.path, axis=0).T)
    if len(d.path) < 3 or seg.sum() < m.path_align_threshold_to_consider:
        return 0.0
    if d.furthest() < m.path_align_offset_from_furthest:
        return 0.0
    along = np.concatenate([[0.0], np.cumsum(seg)])[:-1]  # arc length at path points 0 .. N - 2
    valid = d.valid()
    beyond = np.nonzero((along > m.path_align_occupancy_check_min_distance)
                        & (np.arange(len(along)) >= d.furthest()))[0]
    check = int(beyond[0]) if beyond.size else len(along)
    invalid = np.cumsum(~valid[:check])
    if np.any((invalid / max(check, 1) > m.path_align_max_path_occupancy_ratio) & (invalid > 2)):
        return 0.0
    step = m.path_align_trajectory_point_step
    tx, ty = d.x[::step], d.y[::step]
    s = np.cumsum(np.hypot(np.diff(tx, axis=0), np.diff(ty, axis=0)), axis=0)  # (P - 1, B)
    hi = np.minimum(np.searchsorted(along, s, side="right"), len(along) - 1)
    lo = np.maximum(hi - 1, 0)
    idx = np.where((s - along[lo] < along[hi] - s) & (hi > 0), lo, hi)
    ok = valid[idx]
    dist = np.hypot(d.path[idx, 0] - tx[1:], d.path[idx, 1] - ty[1:])
    n = ok.sum(axis=0)
    mean = np.where(n > 0, np.sum(np.where(ok, dist, 0.0), axis=0) / np.maximum(n, 1), 0.0)
    return m.path_align_weight * mean


def path_follow(d: CriticData, m: MPPIConfig) -> np.ndarray:
    """PathFollowCritic: distance of the trajectory ends to the first free path point
    `offset_from_furthest` beyond the furthest reached one; off near the goal."""
    if len(d.path) < 2 or d.goal_distance() < m.path_follow_threshold_to_consider:
        return 0.0
    last = len(d.path) - 1
    idx = min(d.furthest() + m.path_follow_offset_from_furthest, last)
    valid = d.valid()
    while idx < last - 1 and not valid[idx]:
        idx += 1
    return m.path_follow_weight * np.hypot(d.x[-1] - d.path[idx, 0], d.y[-1] - d.path[idx, 1])


def path_angle(d: CriticData, m: MPPIConfig) -> np.ndarray:
    """PathAngleCritic (forward preference): when the robot faces away from the path point
    `offset_from_furthest` ahead by more than max_angle_to_furthest, the mean heading
    error of the trajectories towards it."""
    if d.goal_distance() < m.path_angle_threshold_to_consider:
        return 0.0
    idx = min(d.furthest() + m.path_angle_offset_from_furthest, len(d.path) - 1)
    gx, gy = d.path[idx]
    if abs(_wrap(np.arctan2(gy - d.pose[1], gx - d.pose[0]) - d.pose[2])) < m.path_angle_max_angle_to_furthest:
        return 0.0
    err = np.abs(_wrap(np.arctan2(gy - d.y, gx - d.x) - d.yaw))
    return m.path_angle_weight * np.mean(err, axis=0)


def prefer_forward(d: CriticData, m: MPPIConfig) -> np.ndarray:
    """PreferForwardCritic: time spent driving backwards; off near the goal."""
    if d.goal_distance() < m.prefer_forward_threshold_to_consider:
        return 0.0
    return m.prefer_forward_weight * np.sum(np.maximum(-d.vx, 0.0) * d.model_dt, axis=0)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi
