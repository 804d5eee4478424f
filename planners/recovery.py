"""Recovery behaviours of Nav2's default tree, run round-robin by the Navigator:
clear costmaps, spin 1.57 rad, wait 5 s, back up 0.30 m at `backup_speed` (RecoveryConfig).

Each behaviour is a small state machine driven by sim time: `start(t, pose)` then
`step(t, pose, grid) -> (Command, state)` with state "running", "succeeded" or
"failed". Spin and back-up check their motion ahead with the footprint
(`simulate_ahead_time`) and give up after `time_allowance` seconds.
"""

from __future__ import annotations

import math
from typing import Callable, Literal

import numpy as np

from planners.config import NavConfig
from planners.controller import FootprintChecker, project_arc
from planners.costmap import CostGrid
from planners.types import Command, Pose2D

State = Literal["running", "succeeded", "failed"]
STOP = Command(0.0, 0.0)


class ClearCostmaps:
    """Reset the obstacle layer (Nav2 ClearEntireCostmap, local and global)."""

    name = "clear_costmaps"

    def __init__(self, cfg: NavConfig, checker: FootprintChecker, clear: Callable[[], None]) -> None:
        self._clear = clear

    def start(self, t: float, pose: Pose2D) -> None:
        self._clear()

    def step(self, t: float, pose: Pose2D, grid: CostGrid) -> tuple[Command, State]:
        return STOP, "succeeded"


class Spin:
    """Turn in place by spin_dist (counter-clockwise), trapezoidal speed profile."""

    name = "spin"

    def __init__(self, cfg: NavConfig, checker: FootprintChecker, clear: Callable[[], None]) -> None:
        self.r, self.checker = cfg.recovery, checker

    def start(self, t: float, pose: Pose2D) -> None:
        self.t0, self.last_yaw, self.turned = t, pose.yaw, 0.0

    def step(self, t: float, pose: Pose2D, grid: CostGrid) -> tuple[Command, State]:
        r = self.r
        self.turned += abs(math.remainder(pose.yaw - self.last_yaw, math.tau))
        self.last_yaw = pose.yaw
        remaining = r.spin_dist - self.turned
        if remaining <= 0:
            return STOP, "succeeded"
        if t - self.t0 > r.time_allowance:
            return STOP, "failed"
        w = min(r.max_rotational_vel, max(r.min_rotational_vel, math.sqrt(2 * r.rotational_acc_lim * remaining)))
        horizon = min(r.simulate_ahead_time, remaining / w)
        times = np.linspace(0.0, horizon, max(2, int(math.ceil(horizon * w / 0.05)) + 1))
        if self.checker.in_collision(grid, project_arc(pose, 0.0, w, times)):
            return STOP, "failed"
        return Command(0.0, w), "running"


class Wait:
    """Stand still for wait_duration seconds."""

    name = "wait"

    def __init__(self, cfg: NavConfig, checker: FootprintChecker, clear: Callable[[], None]) -> None:
        self.duration = cfg.recovery.wait_duration

    def start(self, t: float, pose: Pose2D) -> None:
        self.t0 = t

    def step(self, t: float, pose: Pose2D, grid: CostGrid) -> tuple[Command, State]:
        return STOP, ("succeeded" if t - self.t0 >= self.duration else "running")


class BackUp:
    """Drive straight backwards backup_dist at backup_speed."""

    name = "backup"

    def __init__(self, cfg: NavConfig, checker: FootprintChecker, clear: Callable[[], None]) -> None:
        self.r, self.checker, self.res = cfg.recovery, checker, cfg.costmap.resolution

    def start(self, t: float, pose: Pose2D) -> None:
        self.t0, self.p0 = t, (pose.x, pose.y)

    def step(self, t: float, pose: Pose2D, grid: CostGrid) -> tuple[Command, State]:
        r = self.r
        remaining = r.backup_dist - math.hypot(pose.x - self.p0[0], pose.y - self.p0[1])
        if remaining <= 0:
            return STOP, "succeeded"
        if t - self.t0 > r.time_allowance:
            return STOP, "failed"
        horizon = min(r.simulate_ahead_time, remaining / r.backup_speed)
        times = np.linspace(0.0, horizon, max(2, int(math.ceil(horizon * r.backup_speed / self.res)) + 1))
        if self.checker.in_collision(grid, project_arc(pose, -r.backup_speed, 0.0, times)):
            return STOP, "failed"
        return Command(-r.backup_speed, 0.0), "running"


# Nav2 default RoundRobin order.
BEHAVIOURS = (ClearCostmaps, Spin, Wait, BackUp)
