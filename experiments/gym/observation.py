"""Observation and action of the environment, as pure functions of an `Episode`.

The environment and the study's policy driver (`experiments.rl.driver`) both call
`observe`, `action_space` and `to_command`, so a policy sees the same numbers in a
trial as in training.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from experiments.gym.config import GlassNavConfig
from planners.types import Command

F32_MAX = float(np.finfo(np.float32).max)  # "no finite bound" without Box's infinity warning


def goal_vector(pose: tuple[float, float, float], goal: tuple[float, float]) -> np.ndarray:
    """(distance m, bearing rad in [-pi, pi]) of the goal in the robot frame; (2,) float32.
    A positive bearing is to the robot's left (counter-clockwise)."""
    dx, dy = goal[0] - pose[0], goal[1] - pose[1]
    bearing = math.atan2(dy, dx) - pose[2]
    bearing = math.atan2(math.sin(bearing), math.cos(bearing))
    return np.array([math.hypot(dx, dy), bearing], dtype=np.float32)


def egocentric_costmap(grid, pose: tuple[float, float, float], size: int, resolution: float) -> np.ndarray:
    """(1, size, size) uint8 crop of a `planners.costmap.CostGrid` centred on the robot.

    Row 0 is ahead of the robot and column 0 to its left (forward is up, like a camera
    image); each cell takes the cost of the grid cell under its centre (nearest, Nav2
    values, lethal outside the grid), so the crop holds exactly the planner's costs.
    """
    offsets = (size / 2 - np.arange(size) - 0.5) * resolution  # forward for rows, left for columns
    fwd, left = np.meshgrid(offsets, offsets, indexing="ij")
    c, s = math.cos(pose[2]), math.sin(pose[2])
    xs = pose[0] + c * fwd - s * left
    ys = pose[1] + s * fwd + c * left
    return grid.cost_at(xs, ys)[None]


def _limits(cfg: GlassNavConfig) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the command (vx m/s, wz rad/s): the robot's limits, vx >= 0 without reverse."""
    r = cfg.nav.robot
    high = np.array([r.max_linear_vel, r.max_angular_vel])
    low = np.array([-r.max_linear_vel if cfg.reverse else 0.0, -r.max_angular_vel])
    return low, high


def _physical_box(cfg: GlassNavConfig) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of a physical action: the command's limits, or +-limits for a residual."""
    low, high = _limits(cfg)
    return (-high if cfg.controller == "residual" else low), high


def action_space(cfg: GlassNavConfig) -> spaces.Box:
    """Box (vx, wz): the robot's limits (planners.config.RobotConfig; vx >= 0 without
    `reverse`), or [-1, 1]^2 when `normalized_actions`. In residual mode the box bounds
    the residual: [-limit, limit] on each axis."""
    if cfg.normalized_actions:
        return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    low, high = _physical_box(cfg)
    return spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)


def to_command(action, cfg: GlassNavConfig, base: Command | None = None) -> Command:
    """The robot command of an action: mapped linearly from [-1, 1] onto the action box if
    `normalized_actions`, added to `base` (the navigator's command, residual mode), then
    clipped to the robot limits."""
    a = np.asarray(action, dtype=np.float64).reshape(-1)
    if a.shape != (2,) or not np.isfinite(a).all():
        raise ValueError(f"action: expected 2 finite numbers (vx, wz), got {np.asarray(action)!r}")
    lo, hi = _physical_box(cfg)
    if cfg.normalized_actions:
        a = lo + (np.clip(a, -1.0, 1.0) + 1.0) / 2.0 * (hi - lo)
    a = np.clip(a, lo, hi)
    if base is not None:
        a = a + (base.vx, base.wz)
    low, high = _limits(cfg)
    a = np.clip(a, low, high)
    return Command(float(a[0]), float(a[1]))


def observation_space(cfg: GlassNavConfig) -> spaces.Dict:
    """Dict of the keys `observe` returns (flat, as stable-baselines3 needs)."""
    keys: dict[str, spaces.Space] = {
        "goal": spaces.Box(np.array([0.0, -math.pi], np.float32), np.array([F32_MAX, math.pi], np.float32),
                           dtype=np.float32)}
    if cfg.include_costmap:
        keys["costmap"] = spaces.Box(0, 255, shape=(1, cfg.costmap_size, cfg.costmap_size), dtype=np.uint8)
    if cfg.include_rgb:
        keys["rgb"] = spaces.Box(0, 255, shape=(cfg.height, cfg.width, 3), dtype=np.uint8)
    if cfg.include_depth:
        keys["depth"] = spaces.Box(0.0, F32_MAX, shape=(cfg.height, cfg.width), dtype=np.float32)
    if cfg.controller == "residual":
        r = _limits(cfg)[1].astype(np.float32)
        keys["nav_cmd"] = spaces.Box(-r, r, dtype=np.float32)  # m/s, rad/s
    return spaces.Dict(keys)


def observe(episode, depth: np.ndarray | None, cfg: GlassNavConfig, nav_cmd: Command | None = None) -> dict:
    """The observation of `episode` now (new arrays every call).

    Args:
        episode: an `experiments.study.episode.Episode` (pose, goal, navigator costmap, last frame).
        depth: (H, W) float32 metres of the latest perception tick (the source's output).
        nav_cmd: the navigator's command for this tick (residual mode).
    Returns:
        goal (2,) float32; costmap (1, S, S) uint8; rgb (H, W, 3) uint8; depth (H, W) float32
        (0 = unknown); nav_cmd (2,) float32: the keys the config includes.
    """
    pose = episode.pose
    obs = {"goal": goal_vector(pose, episode.nav.goal)}
    if cfg.include_costmap:
        obs["costmap"] = egocentric_costmap(episode.nav.costmap.grid, pose, cfg.costmap_size, cfg.costmap_resolution)
    if cfg.include_rgb:
        obs["rgb"] = episode.last_observation.frame.rgb.copy()
    if cfg.include_depth:
        obs["depth"] = np.asarray(depth, dtype=np.float32).copy()
    if cfg.controller == "residual":
        cmd = nav_cmd or Command(0.0, 0.0)
        obs["nav_cmd"] = np.array([cmd.vx, cmd.wz], dtype=np.float32)
    return obs
