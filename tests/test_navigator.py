"""Closed-loop tests of planners.Navigator on a pure-numpy 2D world: a kinematic
unicycle with the Go2-sized footprint, and a forward depth camera whose image is
raycast from a 2D occupancy grid (walls of fixed height, a floor at z = 0).
Glass cells collide but are invisible to the camera (the rays leak through)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners import GridMap, NavConfig, Navigator, RecoveryConfig
from planners.controller import footprint_points

RES = 0.05
WALL_H = 1.0
CAM_OFFSET = (0.30, 0.0, 0.35)  # base frame: forward, left, up (m)
W, H = 160, 90
K = np.array([[W / 2 / math.tan(math.radians(43.5)), 0, W / 2],
              [0, H / 2 / math.tan(math.radians(29.0)), H / 2], [0, 0, 1.0]])


class World2D:
    """Occupancy (ny, nx) on a RES lattice from (0, 0); `glass` cells are invisible."""

    def __init__(self, size=(8.0, 5.0)) -> None:
        self.nx, self.ny = int(round(size[0] / RES)), int(round(size[1] / RES))
        self.occ = np.zeros((self.ny, self.nx), bool)
        self.glass = np.zeros_like(self.occ)
        self.add_box(0, size[0], 0, 0.1)
        self.add_box(0, size[0], size[1] - 0.1, size[1])
        self.add_box(0, 0.1, 0, size[1])
        self.add_box(size[0] - 0.1, size[0], 0, size[1])
        self.known = self.occ.copy()  # the static map: walls so far

    def add_box(self, x0, x1, y0, y1, glass=False) -> None:
        c0, c1 = int(round(x0 / RES)), int(round(x1 / RES))
        r0, r1 = int(round(y0 / RES)), int(round(y1 / RES))
        self.occ[r0:r1, c0:c1] = True
        if glass:
            self.glass[r0:r1, c0:c1] = True

    def static_map(self) -> GridMap:
        return GridMap(self.known.copy(), (0.0, 0.0), RES)

    def occupied_at(self, x, y, visible_only=False) -> np.ndarray:
        col, row = np.floor(np.asarray(x) / RES).astype(int), np.floor(np.asarray(y) / RES).astype(int)
        inside = (row >= 0) & (row < self.ny) & (col >= 0) & (col < self.nx)
        grid = self.occ & ~self.glass if visible_only else self.occ
        out = np.ones(np.shape(row), bool)
        out[inside] = grid[row[inside], col[inside]]
        return out

    def camera(self, pose) -> tuple[np.ndarray, np.ndarray]:
        """(depth (H, W) float32, 0 = no return; T_world_cam (4, 4)) for a base pose."""
        x, y, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        o = np.array([x + c * CAM_OFFSET[0] - s * CAM_OFFSET[1], y + s * CAM_OFFSET[0] + c * CAM_OFFSET[1],
                      CAM_OFFSET[2]])
        R = np.array([[s, 0, c], [-c, 0, s], [0, -1, 0]], float)  # columns: cam x, y, z in world
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, o
        xn = (np.arange(W) + 0.5 - K[0, 2]) / K[0, 0]
        yn = (np.arange(H) + 0.5 - K[1, 2]) / K[1, 1]
        hdir = R[:2, 2][None, :] + xn[:, None] * R[:2, 0][None, :]  # (W, 2), length sqrt(1 + xn^2)
        norm = np.hypot(hdir[:, 0], hdir[:, 1])
        r = np.arange(0.0, 8.0, 0.01)
        px = o[0] + r[None, :] * (hdir[:, 0] / norm)[:, None]
        py = o[1] + r[None, :] * (hdir[:, 1] / norm)[:, None]
        hit = self.occupied_at(px, py, visible_only=True)
        first = np.where(hit.any(axis=1), hit.argmax(axis=1), -1)
        z_wall = np.where(first >= 0, r[first] / norm, np.inf)  # (W,) planar depth of the wall hit
        height = o[2] - yn[:, None] * z_wall[None, :]  # (H, W)
        depth = np.where((height >= 0) & (height <= WALL_H), z_wall[None, :], np.inf)
        with np.errstate(divide="ignore"):
            z_floor = np.where(yn > 0, o[2] / yn, np.inf)[:, None]
        depth = np.minimum(depth, np.broadcast_to(z_floor, depth.shape))
        depth[~np.isfinite(depth)] = 0.0
        return depth.astype(np.float32), T


def run(world: World2D, start, goal, cfg=NavConfig(), t_max=60.0, dt=0.1, max_steps=None):
    """Closed loop; returns (outcome, commands, navigator) with outcome in
    success / collision / failed / timeout."""
    nav = Navigator(cfg, world.static_map(), goal)
    fp = footprint_points(cfg.robot.footprint_length, cfg.robot.footprint_width, RES / 2)
    x, y, yaw = start
    cmds = []
    steps = int(round(t_max / dt)) if max_steps is None else max_steps
    for k in range(steps):
        t = k * dt
        depth, T = world.camera((x, y, yaw))
        cmd = nav.step(t, (x, y, yaw), depth, K, T)
        cmds.append(cmd)
        if nav.status == "succeeded":
            return "success", cmds, nav
        if nav.status == "failed":
            return "failed", cmds, nav
        x += cmd.vx * math.cos(yaw) * dt
        y += cmd.vx * math.sin(yaw) * dt
        yaw += cmd.wz * dt
        c, s = math.cos(yaw), math.sin(yaw)
        px, py = x + c * fp[:, 0] - s * fp[:, 1], y + s * fp[:, 0] + c * fp[:, 1]
        if world.occupied_at(px, py).any():
            nav.hit_glass = bool(world.occupied_at(px, py).any() and not world.occupied_at(px, py, True).any())
            return "collision", cmds, nav
    return "timeout", cmds, nav


def wall_world(glass: bool) -> World2D:
    w = World2D()
    w.add_box(4.0, 4.1, 1.2, 3.8, glass=glass)  # unknown to the static map
    return w


START, GOAL = (1.0, 2.5, 0.0), (7.0, 2.5)


def test_camera_harness_sees_wall_and_floor():
    depth, T = wall_world(glass=False).camera(START)
    assert depth[H // 2, W // 2] == pytest.approx(4.0 - 1.3, abs=0.02)  # the unknown wall, straight ahead
    assert depth[-1, W // 2] == pytest.approx(0.35 / ((H - 0.5 - H / 2) / K[1, 1]), rel=1e-5)  # floor
    depth_g, _ = wall_world(glass=True).camera(START)
    assert depth_g[H // 2, W // 2] == pytest.approx(8.0 - 0.1 - 1.3, abs=0.02)  # leaks to the far wall


def test_reaches_goal_around_visible_wall():
    outcome, cmds, nav = run(wall_world(glass=False), START, GOAL)
    assert outcome == "success", nav.events
    assert max(abs(c.vx) for c in cmds) <= 0.5 + 1e-12 and max(abs(c.wz) for c in cmds) <= 1.0 + 1e-12


def test_collides_with_invisible_glass_wall():
    outcome, _, nav = run(wall_world(glass=True), START, GOAL)
    assert outcome == "collision" and nav.hit_glass, (outcome, nav.events)


def test_deterministic_commands():
    a = run(wall_world(glass=False), START, GOAL, max_steps=120)[1]
    b = run(wall_world(glass=False), START, GOAL, max_steps=120)[1]
    assert len(a) == len(b) and a == b


def test_blocked_goal_fails_after_bounded_recoveries():
    w = World2D()
    w.add_box(3.0, 3.1, 0.1, 4.9)  # an unknown wall closing the room
    cfg = NavConfig(recovery=RecoveryConfig(wait_duration=1.0, movement_time_allowance=3.0))
    outcome, _, nav = run(w, START, GOAL, cfg=cfg, t_max=300.0)
    assert outcome == "failed", (outcome, nav.events)
    assert nav.recoveries == cfg.recovery.number_of_retries
    started = [e for _, e in nav.events if e.startswith("start ")]
    assert started[:4] == ["start clear_costmaps", "start spin", "start wait", "start backup"]


def test_navigator_api_checks_and_debug():
    w = wall_world(glass=False)
    with pytest.raises(ValueError, match="goal"):
        Navigator(NavConfig(), w.static_map(), (50.0, 2.5))
    nav = Navigator(NavConfig(), w.static_map(), GOAL)
    depth, T = w.camera(START)
    nav.step(0.0, START, depth, K, T)
    dbg = nav.debug()
    assert dbg.costs.shape == w.known.shape and dbg.status == "running" and dbg.behaviour == "navigate"
    assert len(dbg.path) > 0 and np.allclose(dbg.path[-1], GOAL)
    with pytest.raises(ValueError, match="time must not go back"):
        nav.step(-1.0, START, depth, K, T)
