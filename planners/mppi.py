"""A sampling local controller after Nav2's MPPI controller (nav2_mppi_controller), numpy only.

One `compute` (Optimizer::evalControl, DiffDrive model), per iteration:
1. noised controls: the control sequence (T,) plus noise (T, B) ~ N(0, vx_std / wz_std),
   drawn once from the seeded Generator at construction and on each reset
   (`regenerate_noises` off, Nav2's default) or every iteration (on);
2. motion model: velocities start at the current speed and follow the noised controls
   within the acceleration limits (ax_min/ax_max, az_max) per model_dt; integrate the
   poses (yaw first, then x, y with the previous step's heading);
3. critics (planners/mppi_critics.py) score the B trajectories on the local costmap;
4. costs += gamma / std^2 * sum_t (noised - sequence) * sequence; softmax weights
   exp(-(cost - min) / temperature); the new sequence is the weighted mean of the noised
   controls, smoothed by the 9-point Savitzky-Golay filter with the last 4 commands, then
   clamped to the velocity limits.
If every trajectory collides the optimizer resets and retries (retry_attempt_limit), then
reports a collision (Nav2's NoValidControl). The command is the sequence's element 1 and
the sequence is shifted by the control period in model_dt steps (Nav2 needs
controller_period == model_dt and shifts by one; the testbed's 10 Hz control shifts two).
Velocity and acceleration limits are MPPIConfig's capped by RobotConfig's. Arrays are
time-major (T, B) float32, as Nav2 computes in float.
"""

from __future__ import annotations

import math

import numpy as np

from planners.config import NavConfig
from planners.controller import ControlResult
from planners.costmap import CostGrid, inflation_cost
from planners.mppi_critics import (CriticData, constraint, cost, goal, path_align, path_angle, path_follow,
                                   prefer_forward)
from planners.types import Command, Pose2D

SGF = np.array([-21.0, 14.0, 39.0, 54.0, 59.0, 54.0, 39.0, 14.0, -21.0]) / 231.0  # quadratic, 9 points


class MPPIController:
    """compute(pose, path, grid, speed, period) -> ControlResult, seeded by `seed`."""

    def __init__(self, cfg: NavConfig, seed: int = 0) -> None:
        self.cfg, self.m = cfg, cfg.mppi
        r, m = cfg.robot, cfg.mppi
        self.vx_max, self.vx_min = min(m.vx_max, r.max_linear_vel), max(m.vx_min, -r.max_linear_vel)
        self.wz_max = min(m.wz_max, r.max_angular_vel)
        self.ax_max, self.ax_min = min(m.ax_max, r.max_linear_accel), max(m.ax_min, -r.max_linear_accel)
        self.az_max = min(m.az_max, r.max_angular_accel)
        self.rng = np.random.default_rng(seed)
        self.outline = _outline(r.footprint_length, r.footprint_width, cfg.costmap.resolution / 2)
        c = cfg.costmap
        self.possible_collision_cost = float(inflation_cost(np.array([r.circumscribed_radius / c.resolution]),
                                                            c.resolution, r.inscribed_radius, c.inflation_radius,
                                                            c.cost_scaling_factor)[0])
        self.reset()

    def reset(self) -> None:
        """Zero control sequence and history, fresh noises (Optimizer::reset)."""
        t = self.m.time_steps
        self.u_vx, self.u_wz = np.zeros(t, np.float32), np.zeros(t, np.float32)
        self.history = [(0.0, 0.0)] * 4
        self._draw_noises()

    def compute(self, pose: Pose2D, path: np.ndarray, grid: CostGrid, speed: Command,
                period: float | None = None) -> ControlResult:
        """Command for `pose` following `path` (N, 2) world metres on the local costmap `grid`;
        speed: the current command; period: s until the next call (default model_dt)."""
        m = self.m
        xy = np.array([pose.x, pose.y])
        closest, local = self._local_path(path, xy)
        data = None
        for _ in range(m.retry_attempt_limit + 1):
            for _ in range(m.iteration_count):
                data = self._iterate(pose, speed, local, path[-1], grid)
            if not data.fail:
                break
            self.reset()
        if data.fail:
            return ControlResult(Command(0.0, 0.0), True, (float(path[-1][0]), float(path[-1][1])), 0.0, closest,
                                 False)
        cmd = Command(float(self.u_vx[1]), float(self.u_wz[1]))
        self.history = self.history[1:] + [(cmd.vx, cmd.wz)]
        self._shift(max(1, int(round((period or m.model_dt) / m.model_dt))))
        carrot = local[min(data.furthest(), len(local) - 1)]
        return ControlResult(cmd, False, (float(carrot[0]), float(carrot[1])), 0.0, closest, False)

    # ------------------------------------------------------------------ internals

    def _draw_noises(self) -> None:
        m, shape = self.m, (self.m.time_steps, self.m.batch_size)
        self.noise_vx = self.rng.standard_normal(shape, dtype=np.float32) * np.float32(m.vx_std)
        self.noise_wz = self.rng.standard_normal(shape, dtype=np.float32) * np.float32(m.wz_std)

    def _local_path(self, path: np.ndarray, xy: np.ndarray) -> tuple[int, np.ndarray]:
        """Closest path index (searched within half the local window) and the path from it
        to the first point beyond prune_distance (PathHandler::transformPath)."""
        seg = np.hypot(*np.diff(path, axis=0).T) if len(path) > 1 else np.zeros(0)
        along = np.concatenate([[0.0], np.cumsum(seg)])
        search = int(np.searchsorted(along, self.cfg.local_costmap.rolling_window_size / 2, side="right"))
        d = np.hypot(*(path[:max(search, 1)] - xy).T)
        closest = int(np.argmin(d))
        far = np.nonzero(np.hypot(*(path[closest:] - xy).T) > self.m.prune_distance)[0]
        end = closest + (int(far[0]) if far.size else len(path) - closest)
        return closest, path[closest:max(end, closest + 1)]

    def _iterate(self, pose: Pose2D, speed: Command, path: np.ndarray, goal_xy: np.ndarray,
                 grid: CostGrid) -> CriticData:
        m = self.m
        if m.regenerate_noises:
            self._draw_noises()
        dt = np.float32(m.model_dt)
        cvx, cwz = self.u_vx[:, None] + self.noise_vx, self.u_wz[:, None] + self.noise_wz  # (T, B)
        vx, wz = self._predict(cvx, cwz, speed)
        yaw = np.float32(pose.yaw) + np.cumsum(wz * dt, axis=0)
        heading = np.concatenate([np.full((1, yaw.shape[1]), pose.yaw, np.float32), yaw[:-1]], axis=0)
        x = np.float32(pose.x) + np.cumsum(vx * np.cos(heading) * dt, axis=0)
        y = np.float32(pose.y) + np.cumsum(vx * np.sin(heading) * dt, axis=0)
        d = CriticData(x, y, yaw, vx, wz, np.array([pose.x, pose.y, pose.yaw]), path, np.asarray(goal_xy, float),
                       grid, m.model_dt)
        costs = constraint(d, m, self.vx_min, self.vx_max)
        costs = costs + cost(d, m, lambda poses: self._footprint_cost(grid, poses), self.possible_collision_cost)
        for critic in (goal, path_align, path_follow, path_angle, prefer_forward):
            costs = costs + critic(d, m)
        for std, noise, u in ((m.vx_std, self.noise_vx, self.u_vx), (m.wz_std, self.noise_wz, self.u_wz)):
            if std > 0:  # noised - sequence is the noise
                costs = costs + m.gamma / std ** 2 * (u @ noise)
        w = np.exp(-(costs - costs.min()) / m.temperature).astype(np.float32)
        w /= w.sum()
        self.u_vx, self.u_wz = cvx @ w, cwz @ w
        self._smooth()
        self.u_vx = np.clip(self.u_vx, self.vx_min, self.vx_max)
        self.u_wz = np.clip(self.u_wz, -self.wz_max, self.wz_max)
        return d

    def _predict(self, cvx: np.ndarray, cwz: np.ndarray, speed: Command) -> tuple[np.ndarray, np.ndarray]:
        """DiffDriveMotionModel::predict: (T, B) velocities from the current speed, each step
        following the previous step's noised control within the acceleration limits
        (decelerating towards zero uses |ax_min|, speeding up ax_max, either direction)."""
        m = self.m
        up, down, dw = (np.float32(m.model_dt * a) for a in (self.ax_max, -self.ax_min, self.az_max))
        vx, wz = np.empty_like(cvx), np.empty_like(cwz)
        vx[0], wz[0] = speed.vx, speed.wz
        for i in range(1, m.time_steps):
            prev = vx[i - 1]
            if up == down:
                np.clip(cvx[i - 1], prev - up, prev + up, out=vx[i])
            else:  # forward: [prev - down, prev + up]; backward: [prev - up, prev + down]
                fwd = prev > 0
                np.clip(cvx[i - 1], prev - np.where(fwd, down, up), prev + np.where(fwd, up, down), out=vx[i])
            np.clip(cwz[i - 1], wz[i - 1] - dw, wz[i - 1] + dw, out=wz[i])
        return vx, wz

    def _smooth(self) -> None:
        """savitskyGolayFilter: in place along the sequence, the 4 last commands before it
        and the last element repeated after it; sequences under 21 points stay as they are."""
        n = len(self.u_vx)
        if n - 1 < 20:
            return
        coef = SGF.tolist()
        for k, seq in enumerate((self.u_vx, self.u_wz)):
            vals = [h[k] for h in self.history] + seq.tolist() + [float(seq[-1])] * 4  # 4 before, 4 after
            for i in range(4, n + 4):
                vals[i] = sum(c * v for c, v in zip(coef, vals[i - 4:i + 5]))
            seq[:] = vals[4:n + 4]

    def _shift(self, k: int) -> None:
        """Drop k steps from the front, repeating the last control (shiftControlSequence)."""
        k = min(k, len(self.u_vx) - 1)
        for seq in (self.u_vx, self.u_wz):
            seq[:-k] = seq[k:].copy()
            seq[-k:] = seq[-k - 1]

    def _footprint_cost(self, grid: CostGrid, poses: np.ndarray) -> np.ndarray:
        """Max cost on the footprint outline at each pose (P, 3); LETHAL off the grid."""
        c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
        px = poses[:, 0][:, None] + c * self.outline[None, :, 0] - s * self.outline[None, :, 1]
        py = poses[:, 1][:, None] + s * self.outline[None, :, 0] + c * self.outline[None, :, 1]
        return grid.cost_at(px, py).max(axis=1).astype(np.float64)


def _outline(length: float, width: float, spacing: float) -> np.ndarray:
    """(M, 2) points along the rectangle's edges, at most `spacing` apart (robot frame)."""
    hl, hw = length / 2, width / 2
    corners = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw], [hl, hw]])
    pts = []
    for a, b in zip(corners[:-1], corners[1:]):
        k = max(1, int(math.ceil(np.hypot(*(b - a)) / spacing)))
        pts.append(a + (b - a) * (np.arange(k) / k)[:, None])
    return np.concatenate(pts)
