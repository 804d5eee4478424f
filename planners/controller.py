"""Regulated Pure Pursuit (after Nav2's nav2_regulated_pure_pursuit_controller).

Per step: prune the path to the closest point, pick the carrot at the (speed-scaled)
lookahead distance on the path (interpolated), and either rotate in place towards it
(heading error > rotate_to_heading_min_angle) or follow the arc through it at the
desired speed reduced by curvature, by proximity to obstacles (the cost under the
robot turned back into a distance with the inflation law) and when approaching the
goal. The commanded arc is projected ahead up to 1 s (no further than the carrot) and
checked with the rectangular footprint on the costmap; a lethal cell means collision.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from planners.config import NavConfig
from planners.costmap import CostGrid
from planners.types import (INSCRIBED_INFLATED_OBSTACLE, LETHAL_OBSTACLE, NO_INFORMATION, Command,
                            Pose2D)


class ControlResult(NamedTuple):
    """cmd: the regulated command (before acceleration limits); collision: the
    projected arc hits a lethal cell; carrot: (x, y) world; lookahead: metres;
    closest: index of the path point nearest the robot; rotating: rotate-in-place."""

    cmd: Command
    collision: bool
    carrot: tuple[float, float]
    lookahead: float
    closest: int
    rotating: bool


def footprint_points(length: float, width: float, spacing: float) -> np.ndarray:
    """(M, 2) points filling the rectangle centred on the base (robot frame), metres."""
    nx = max(2, int(math.ceil(length / spacing)) + 1)
    ny = max(2, int(math.ceil(width / spacing)) + 1)
    gx, gy = np.meshgrid(np.linspace(-length / 2, length / 2, nx), np.linspace(-width / 2, width / 2, ny))
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def footprint_cost(grid: CostGrid, pts: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Max cost under the footprint `pts` (M, 2) at each pose (P, 3) = (x, y, yaw) -> (P,) uint8."""
    poses = np.atleast_2d(poses)
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    x = poses[:, 0][:, None] + c * pts[None, :, 0] - s * pts[None, :, 1]
    y = poses[:, 1][:, None] + s * pts[None, :, 0] + c * pts[None, :, 1]
    return grid.cost_at(x, y).max(axis=1)


def project_arc(pose: Pose2D, vx: float, wz: float, times: np.ndarray) -> np.ndarray:
    """Poses (T, 3) reached from `pose` under constant (vx, wz) after `times` (T,) s."""
    th = pose.yaw + wz * times
    if abs(wz) < 1e-9:
        x = pose.x + vx * times * math.cos(pose.yaw)
        y = pose.y + vx * times * math.sin(pose.yaw)
    else:
        r = vx / wz
        x = pose.x + r * (np.sin(th) - math.sin(pose.yaw))
        y = pose.y - r * (np.cos(th) - math.cos(pose.yaw))
    return np.stack([np.broadcast_to(x, th.shape), np.broadcast_to(y, th.shape), th], axis=1)


def _carrot(path: np.ndarray, start: int, robot: np.ndarray, lookahead: float) -> np.ndarray:
    """First point at distance `lookahead` from the robot along path[start:], interpolated
    on the crossing segment (circle-segment intersection); the last point if none."""
    d = np.hypot(*(path[start:] - robot).T)
    beyond = np.nonzero(d >= lookahead)[0]
    if beyond.size == 0:
        return path[-1]
    j = start + int(beyond[0])
    if j == start:
        return path[j]
    p, q = path[j - 1] - robot, path[j] - robot
    dq = q - p
    a, b, c = dq @ dq, 2 * p @ dq, p @ p - lookahead ** 2
    disc = max(b * b - 4 * a * c, 0.0)
    t = (-b + math.sqrt(disc)) / (2 * a) if a > 0 else 1.0
    return robot + p + min(max(t, 0.0), 1.0) * dq


class FootprintChecker:
    """Collision test of the filled rectangular footprint on a cost grid (recoveries, RPP)."""

    def __init__(self, cfg: NavConfig) -> None:
        r = cfg.robot
        self.footprint = footprint_points(r.footprint_length, r.footprint_width, cfg.costmap.resolution / 2)

    def in_collision(self, grid: CostGrid, poses: np.ndarray) -> bool:
        """True if the footprint at any pose (P, 3) touches a lethal (or unknown) cell."""
        cost = footprint_cost(grid, self.footprint, poses)
        return bool(np.any((cost >= LETHAL_OBSTACLE)))


class RegulatedPurePursuit(FootprintChecker):
    """Stateless RPP on a path; `compute` returns a ControlResult."""

    def __init__(self, cfg: NavConfig) -> None:
        super().__init__(cfg)
        self.cfg = cfg

    def reset(self) -> None:
        """RPP keeps no state between steps."""

    def compute(self, pose: Pose2D, path: np.ndarray, grid: CostGrid, speed: Command,
                period: float | None = None) -> ControlResult:
        """Command for `pose` following `path` (N, 2) world metres, N >= 1.

        speed: the current command (sets the lookahead when velocity scaling is on);
        period: the control period (unused: RPP is stateless).
        """
        c, rob = self.cfg.controller, self.cfg.robot
        xy = np.array([pose.x, pose.y])
        closest = int(np.argmin(np.hypot(*(path - xy).T)))
        if c.use_velocity_scaled_lookahead_dist:
            lookahead = min(max(abs(speed.vx) * c.lookahead_time, c.min_lookahead_dist), c.max_lookahead_dist)
        else:
            lookahead = c.lookahead_dist
        carrot = _carrot(path, closest, xy, lookahead)
        dx, dy = carrot - xy
        cx = math.cos(pose.yaw) * dx + math.sin(pose.yaw) * dy
        cy = -math.sin(pose.yaw) * dx + math.cos(pose.yaw) * dy
        d2 = cx * cx + cy * cy
        angle = math.atan2(cy, cx)
        rotating = c.use_rotate_to_heading and abs(angle) > c.rotate_to_heading_min_angle and d2 > 1e-12
        if rotating:
            vx, wz = 0.0, math.copysign(min(c.rotate_to_heading_angular_vel, rob.max_angular_vel), angle)
        else:
            curvature = 2.0 * cy / d2 if d2 > 1e-12 else 0.0
            vx = self._regulate(c.desired_linear_vel, curvature, grid, pose, path[closest:], xy)
            wz = vx * curvature
            if abs(wz) > rob.max_angular_vel:  # keep the arc, slow down along it
                vx *= rob.max_angular_vel / abs(wz)
                wz = math.copysign(rob.max_angular_vel, wz)
        collision = False
        if c.use_collision_detection:
            collision = self._collision_ahead(pose, vx, wz, grid, math.sqrt(d2))
        return ControlResult(Command(float(vx), float(wz)), collision, (float(carrot[0]), float(carrot[1])),
                             lookahead, closest, rotating)

    def _regulate(self, vel: float, curvature: float, grid: CostGrid, pose: Pose2D, rest: np.ndarray,
                  xy: np.ndarray) -> float:
        c = self.cfg.controller
        curv_vel = cost_vel = vel
        if c.use_regulated_linear_velocity_scaling and curvature != 0.0:
            radius = abs(1.0 / curvature)
            if radius < c.regulated_linear_scaling_min_radius:
                curv_vel *= 1.0 - abs(radius - c.regulated_linear_scaling_min_radius) / c.regulated_linear_scaling_min_radius
        cost = int(grid.cost_at(pose.x, pose.y))
        if c.use_cost_regulated_linear_velocity_scaling and cost not in (0, NO_INFORMATION):
            k = self.cfg.costmap.cost_scaling_factor
            dist = -math.log(min(cost, INSCRIBED_INFLATED_OBSTACLE - 1) / (INSCRIBED_INFLATED_OBSTACLE - 1)) / k
            dist += self.cfg.robot.inscribed_radius
            if cost >= INSCRIBED_INFLATED_OBSTACLE:
                dist = self.cfg.robot.inscribed_radius
            if dist < c.cost_scaling_dist:
                cost_vel *= c.cost_scaling_gain * dist / c.cost_scaling_dist
        v = max(min(curv_vel, cost_vel), c.regulated_linear_scaling_min_speed)
        if c.approach_velocity_scaling_dist > 0:
            seg = np.diff(np.vstack([xy, rest]), axis=0)
            remaining = float(np.hypot(*seg.T).sum()) if len(seg) else 0.0
            if remaining < c.approach_velocity_scaling_dist:
                scaled = v * remaining / c.approach_velocity_scaling_dist
                v = min(v, max(scaled, c.min_approach_linear_velocity))
        return min(v, c.desired_linear_vel)

    def _collision_ahead(self, pose: Pose2D, vx: float, wz: float, grid: CostGrid, carrot_dist: float) -> bool:
        c = self.cfg.controller
        horizon = c.max_allowed_time_to_collision_up_to_carrot
        res = self.cfg.costmap.resolution
        if abs(vx) > 1e-6:
            horizon = min(horizon, carrot_dist / abs(vx))  # no further than the carrot
            dt = res / abs(vx)
        elif abs(wz) > 1e-6:
            dt = res / (self.cfg.robot.circumscribed_radius * abs(wz))
        else:
            dt = horizon
        times = np.arange(0.0, horizon + 1e-9, dt) if horizon > 0 else np.zeros(1)
        return self.in_collision(grid, project_arc(pose, vx, wz, times))
