"""The Navigator: costmap update, replanning, the local controller and recoveries.

A simplified Nav2 `navigate_to_pose_w_replanning_and_recovery` tree, ticked once per
`step` with the sim time passed in (never the wall clock):

- costmaps: the legacy single costmap, or Nav2's local (controller, recoveries) and
  global (planner) costmaps when `local_costmap.enabled`;
- replan at `replan_frequency` and, with `replan_when_blocked`, at once when the
  remaining path crosses a cell of cost >= 253; a planning failure first clears the
  (global) costmap and retries on the next step, then counts as a failure;
- follow the path with the local controller (`local_controller`: RPP or MPPI); an
  imminent collision (MPPI: no valid control) first clears the (local) costmap once per
  attempt, then counts as a failure; so does no progress (progress checker);
- each failure runs the next recovery round-robin (clear, spin, wait, back up); after
  `number_of_retries` recoveries the next failure ends the run as "failed";
- "succeeded" when within `xy_goal_tolerance` of the goal.
Commands are limited by the robot's velocity and acceleration limits.
"""

from __future__ import annotations

import math

import numpy as np

from planners.config import NavConfig
from planners.controller import FootprintChecker, RegulatedPurePursuit
from planners.costmap import LayeredCostmap
from planners.global_planner import path_blocked, plan
from planners.mppi import MPPIController
from planners.nav2_costmap import Nav2Costmaps
from planners.recovery import BEHAVIOURS, STOP
from planners.types import Command, NavDebug, OccupancyMap, Pose2D, Status

# NavConfig.local_controller -> factory(cfg, seed)
CONTROLLERS = {"rpp": lambda cfg, seed: RegulatedPurePursuit(cfg), "mppi": MPPIController}


class Navigator:
    """Navigate to `goal` (x, y) metres on `static_map` (see planners.types.OccupancyMap).

    seed: of the local controller's random sampling (MPPI); the same seed and inputs give
    bit-identical commands."""

    def __init__(self, cfg: NavConfig, static_map: OccupancyMap, goal: tuple[float, float], seed: int = 0) -> None:
        if not isinstance(cfg, NavConfig):
            raise ValueError(f"cfg: expected NavConfig, got {type(cfg).__name__}")
        self.cfg = cfg
        self.costmap = Nav2Costmaps(cfg, static_map) if cfg.local_costmap.enabled else LayeredCostmap(cfg, static_map)
        gx, gy = (float(v) for v in goal)
        r, c = self.costmap_grid_cell(gx, gy)
        ny, nx = self.costmap.static.shape
        if not (0 <= r < ny and 0 <= c < nx) or not (math.isfinite(gx) and math.isfinite(gy)):
            raise ValueError(f"goal: ({gx}, {gy}) is outside the static map extent")
        self.goal = (gx, gy)
        self.controller = CONTROLLERS[cfg.local_controller](cfg, int(seed))
        self.checker = FootprintChecker(cfg)
        self.behaviours = [b(cfg, self.checker, self.costmap.clear) for b in BEHAVIOURS]
        self.status: Status = "running"
        self.path: np.ndarray | None = None
        self.recoveries = 0
        self.events: list[tuple[float, str]] = []  # (t, what happened), for trial logs
        self._active = None
        self._rr = 0
        self._rr_failed = 0
        self._plan_retry_used = False
        self._ctrl_retry_used = False
        self._last_plan_t = -math.inf
        self._t_prev: float | None = None
        self._dt = 1.0 / cfg.controller.controller_frequency
        self._cmd = STOP
        self._progress: tuple[float, float, float] | None = None  # (t, x, y)

    def costmap_grid_cell(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of a world point on the costmap lattice."""
        res, (x0, y0) = self.costmap.resolution, self.costmap.origin
        return int(math.floor((y - y0) / res)), int(math.floor((x - x0) / res))

    def step(self, t: float, pose: tuple[float, float, float], depth: np.ndarray | None = None,
             K: np.ndarray | None = None, T_world_cam: np.ndarray | None = None) -> Command:
        """One control tick at sim time t (s) and robot pose (x, y, yaw); depth (H, W) float32
        metres (0 = unknown) with K (3, 3) and T_world_cam (4, 4), or None for no frame.
        Returns the command to apply until the next tick."""
        t = float(t)
        if self._t_prev is not None and t < self._t_prev:
            raise ValueError(f"t: {t} is earlier than the previous step's {self._t_prev}; time must not go back")
        dt = t - self._t_prev if self._t_prev is not None else 1.0 / self.cfg.controller.controller_frequency
        self._t_prev, self._dt = t, dt
        pose = Pose2D(*(float(v) for v in pose))
        self.costmap.update((pose.x, pose.y, pose.yaw), depth, K, T_world_cam, t=t)
        if self.status != "running":
            return STOP
        if self.check_goal(t, pose):
            return STOP
        if self._progress is None:
            self._progress = (t, pose.x, pose.y)
        cmd = self._recover(t, pose) if self._active is not None else self._navigate(t, pose)
        return self._limit(cmd, dt)

    def check_goal(self, t: float, pose: tuple[float, float, float]) -> bool:
        """The goal checker (Nav2's SimpleGoalChecker, xy only): a running navigation within
        `xy_goal_tolerance` of the goal succeeds. The one success rule of a trial."""
        if self.status == "running" and math.hypot(self.goal[0] - pose[0],
                                                   self.goal[1] - pose[1]) <= self.cfg.xy_goal_tolerance:
            self._finish(float(t), "succeeded", "goal reached")
        return self.status == "succeeded"

    def debug(self) -> NavDebug:
        """Current costmap, path and state for visualisation."""
        g = self.costmap.debug_grid()
        path = self.path if self.path is not None else np.zeros((0, 2))
        behaviour = self._active.name if self._active is not None else "navigate"
        return NavDebug(g.costs.copy(), g.origin, g.resolution, path.copy(), self.costmap.window_bounds(),
                        self.status, behaviour, self.recoveries)

    # ------------------------------------------------------------------ internals

    def _navigate(self, t: float, pose: Pose2D) -> Command:
        p = self.cfg.planner
        due = self.path is None or t - self._last_plan_t >= 1.0 / p.replan_frequency
        if not due and p.replan_when_blocked and path_blocked(self.costmap.grid, self.path):
            due = True
            self.events.append((t, "path blocked"))
        if due:
            result = plan(self.costmap.grid, (pose.x, pose.y), self.goal, p.cost_travel_multiplier)
            self._last_plan_t = t
            if result.path is None:
                self.path = None
                if not self._plan_retry_used:
                    self._plan_retry_used = True
                    self.costmap.clear_global()
                    self.events.append((t, f"plan failed ({result.reason}); cleared costmap"))
                    return STOP
                return self._fail(t, pose, f"plan failed: {result.reason}")
            self._plan_retry_used = False
            self.path = result.path
        ctrl = self.controller.compute(pose, self.path, self.costmap.controller_grid, self._cmd, period=self._dt)
        self.path = self.path[ctrl.closest:]
        t0, x0, y0 = self._progress
        rec = self.cfg.recovery
        if math.hypot(pose.x - x0, pose.y - y0) >= rec.required_movement_radius:
            self._progress = (t, pose.x, pose.y)
        elif t - t0 > rec.movement_time_allowance:
            return self._fail(t, pose, "no progress")
        if ctrl.collision:
            if not self._ctrl_retry_used:
                self._ctrl_retry_used = True
                self.costmap.clear_local()
                self.events.append((t, "collision ahead; cleared costmap"))
                return STOP
            return self._fail(t, pose, "collision ahead")
        return ctrl.cmd

    def _fail(self, t: float, pose: Pose2D, reason: str) -> Command:
        if self.recoveries >= self.cfg.recovery.number_of_retries:
            self._finish(t, "failed", f"{reason}; {self.recoveries} recoveries used")
            return STOP
        self.recoveries += 1
        self._rr_failed = 0
        self.events.append((t, f"{reason}; recovery {self.recoveries}"))
        self._start_behaviour(t, pose)
        return STOP

    def _start_behaviour(self, t: float, pose: Pose2D) -> None:
        self._active = self.behaviours[self._rr]
        self.events.append((t, f"start {self._active.name}"))
        self._active.start(t, pose)

    def _recover(self, t: float, pose: Pose2D) -> Command:
        cmd, state = self._active.step(t, pose, self.costmap.controller_grid)
        if state == "running":
            return cmd
        self.events.append((t, f"{self._active.name} {state}"))
        self._rr = (self._rr + 1) % len(self.behaviours)
        if state == "succeeded":
            self._active, self.path = None, None
            self._ctrl_retry_used = self._plan_retry_used = False
            self.controller.reset()
            self._progress = (t, pose.x, pose.y)
            return STOP
        self._rr_failed += 1
        if self._rr_failed >= len(self.behaviours):
            self._active = None
            self._finish(t, "failed", "every recovery failed")
            return STOP
        self._start_behaviour(t, pose)
        return STOP

    def _finish(self, t: float, status: Status, why: str) -> None:
        self.status = status
        self.events.append((t, f"{status}: {why}"))

    def _limit(self, cmd: Command, dt: float) -> Command:
        r = self.cfg.robot
        dv, dw = r.max_linear_accel * dt, r.max_angular_accel * dt
        vx = min(max(cmd.vx, self._cmd.vx - dv), self._cmd.vx + dv)
        wz = min(max(cmd.wz, self._cmd.wz - dw), self._cmd.wz + dw)
        vx = min(max(vx, -r.max_linear_vel), r.max_linear_vel)
        wz = min(max(wz, -r.max_angular_vel), r.max_angular_vel)
        self._cmd = Command(float(vx), float(wz))
        return self._cmd
