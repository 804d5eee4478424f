"""One closed-loop episode: a seeded world, the simulator, a depth source and the navigator.

The study's trial loop (`experiments.study.trial`) and the gymnasium environment
(`experiments.gym`) both step an `Episode`, so a trial and an environment rollout
with the same seed, source and commands see the same world, frames and costmap.
One control tick:

    depth, K, T = episode.perceive()          # a depth frame on perception ticks, else Nones
    cmd = episode.navigate(depth, K, T)       # the navigator updates its costmap and decides
    collision = episode.advance(cmd)          # physics for one control period

A driver other than the navigator (an RL policy) calls `episode.update_costmap`
instead of `navigate`, so the costmap it observes is the one the planner would use.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from experiments.study.geodesic import shortest_path_length
from planners.depth_sources import make_depth_source
from planners.navigator import Navigator
from planners.types import Obs
from sim.camera import CameraSpec
from sim.simulator import Simulator
from worlds import build_world
from worlds.static_map import footprint_map

if TYPE_CHECKING:
    from experiments.study.trial import TrialConfig


class Episode:
    """Build the world of `scene` at `seed`, a `source_spec` depth source and the navigator.

    simulate_sensor: run the sensor model on every frame (True: for a video that shows it),
    or None: only when the source reads it (`DepthSource.reads_sensor`).
    Raises ValueError for an unknown scene, source or sensor preset (before any rendering).
    """

    def __init__(self, scene: str, seed: int, source_spec: str, cfg: TrialConfig,
                 simulate_sensor: bool | None = None) -> None:
        self.cfg = cfg
        self.world = build_world(scene, seed)
        self.source = make_depth_source(source_spec)
        self.simulate_sensor = simulate_sensor or getattr(self.source, "reads_sensor", True)
        self.sim = Simulator(self.world, cfg.sensor_config(), CameraSpec(cfg.width, cfg.height, cfg.fovy_deg),
                             seed=seed)
        self.nav = Navigator(cfg.nav, self.world.static_map, self.world.goal, seed=seed)
        self.dt = 1.0 / cfg.control_rate
        self.frame_every = max(1, round(cfg.control_rate / cfg.perception_rate))
        self.steps = 0
        self.travelled = 0.0  # m, path length so far
        self.last_observation = None  # sim.Observation of the latest perception tick

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.sim.pose

    @property
    def time(self) -> float:
        return self.sim.time

    def shortest_path(self) -> float:
        """m: the geodesic start-goal length around every obstacle, glass included (SPL's l_i)."""
        truth = footprint_map(self.world.model)
        return shortest_path_length(truth.occupied, truth.origin, truth.resolution, self.world.start[:2],
                                    self.world.goal, clearance=self.sim.robot_cfg.width / 2)

    def perceive(self) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
        """(depth (H, W) float32 metres from the source, K (3, 3), T_world_cam (4, 4)) on a
        perception tick (every `frame_every`-th control tick), else (None, None, None)."""
        if self.steps % self.frame_every:
            return None, None, None
        obs = self.sim.observe(sensor=self.simulate_sensor)
        self.last_observation = obs
        frame = obs.frame
        depth = self.source(Obs(frame.rgb, obs.sensor_depth, frame.depth, frame.K))
        return depth, frame.K, frame.T_world_cam

    def navigate(self, depth, K, T):
        """The navigator's command for this tick (it updates its costmap with the frame first)."""
        return self.nav.step(self.sim.time, self.sim.pose, depth, K, T)

    def update_costmap(self, depth, K, T) -> None:
        """Mark and clear the navigator's costmap with a frame without asking it for a command."""
        self.nav.costmap.update(self.sim.pose, depth, K, T, t=self.sim.time)

    def advance(self, cmd):
        """Hold `cmd` (vx m/s, wz rad/s) for one control period; the first collision or None.
        Afterwards the navigator's goal checker decides whether the goal is reached."""
        before = self.sim.pose
        collision = self.sim.step(cmd.vx, cmd.wz, self.dt)
        after = self.sim.pose
        self.travelled += math.hypot(after[0] - before[0], after[1] - before[1])
        self.steps += 1
        self.nav.check_goal(self.sim.time, after)
        return collision

    def close(self) -> None:
        self.sim.close()
