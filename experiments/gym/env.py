"""`GlassNavEnv`: the closed-loop glass-navigation task as a gymnasium environment."""

from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np

from experiments.gym.config import TRAIN_SEED_HI, TRAIN_SEED_LO, GlassNavConfig
from experiments.gym.observation import action_space, observation_space, observe, to_command
from experiments.gym.reward import RewardTerms, episode_potential
from experiments.study.episode import Episode
from experiments.study.video_panel import video_panel
from planners.depth_sources import make_depth_source
from worlds import STUDY_WORLDS


class GlassNavEnv(gym.Env):
    """Drive a Go2-sized base to a goal through a room with glass, seeing the world only
    through a depth source's costmap.

    ## Description
    Each reset builds a seeded study world (`experiments.study.episode.Episode`: the
    simulator, the depth source and the Nav2-style navigator, exactly as a study trial
    does). Every control tick the depth source's frame (on perception ticks) marks and
    clears the navigator's costmap; the action drives the robot for `action_repeat`
    ticks. A rollout and a trial with the same world seed and commands see the same
    world, frames and costmap.

    ## Action Space
    `Box(2,)` float32 (vx m/s, wz rad/s) within the robot limits
    (`planners.config.RobotConfig`: |vx| <= 0.5, |wz| <= 1.0 by default; 0 <= vx with
    `reverse=False`), or [-1, 1]^2 mapped onto them when `normalized_actions=True`. With `controller="residual"` the
    action is added to the navigator's command (clipped to the limits): a zero action
    lets the classical stack drive unchanged.

    ## Observation Space
    `Dict` (flat): `goal` (2,) float32 (distance m, bearing rad, left positive) in the
    robot frame; `costmap` (1, S, S) uint8, the navigator's combined costmap (Nav2
    values: 0 free .. 252, 253 inscribed, 254 lethal) cropped around the robot, forward
    up (`include_costmap`, default on); `rgb` (H, W, 3) uint8 and `depth` (H, W) float32
    metres from the source, 0 = unknown, of the latest perception tick (`include_rgb`,
    `include_depth`, default off); `nav_cmd` (2,) float32 in residual mode.

    ## Rewards
    `progress_weight` x (decrease of the distance to the goal, geodesic around the true
    obstacles by default), `- collision_penalty` on a collision, `- time_penalty` per
    simulated second, `+ goal_reward` on success. `info` holds each term as
    `reward_progress`, `reward_collision`, `reward_time`, `reward_goal`; they sum to the reward.

    ## Starting State
    The world's start pose (start and goal regions jittered by the world seed), robot at
    rest, the costmap marked with the first frame. The world seed is `world_seed`,
    `options["world_seed"]`, or drawn from `np_random`; the scene likewise (`options["scene"]`).

    ## Episode End
    `terminated` when the navigator's goal checker reports success (within
    `nav.xy_goal_tolerance` of the goal) or on the first collision; `truncated` when the
    simulated time reaches `time_limit` or, in residual mode, when the navigator gives up.
    `info["outcome"]` is then success / collision / timeout / gave_up (the study's
    outcomes), `info["is_success"]` a bool.

    ## Arguments
    Every field of `experiments.gym.config.GlassNavConfig` as a `gym.make` keyword
    (scene, world_seed, source, sensor, width, height, include_rgb, ...), plus
    `render_mode="rgb_array"` (RGB | sensor depth | depth used | costmap panel). A bad
    value raises ValueError naming it.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None, **kwargs) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: {render_mode!r} is not one of {self.metadata['render_modes']} or None")
        self.cfg = GlassNavConfig.from_kwargs(**kwargs)

        make_depth_source(self.cfg.source)  # a bad source fails here, not at the first reset
        self.render_mode = render_mode
        self.trial_cfg = self.cfg.trial_config()
        self.metadata = {**self.metadata, "render_fps": self.trial_cfg.control_rate / self.cfg.action_repeat}
        self.action_space = action_space(self.cfg)
        self.observation_space = observation_space(self.cfg)
        self.episode = None
        self._depth = None
        self._nav_cmd = None
        self._potential = None
        self._distance = 0.0
        self._outcome: str | None = None

    # ------------------------------------------------------------------ gymnasium API

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"world_seed", "scene"}
        if unknown:
            raise ValueError(f"reset options: unknown {sorted(unknown)}; expected some of ['scene', 'world_seed']")
        scene = options.get("scene", self.cfg.scene)
        if scene is None:
            scene = STUDY_WORLDS[int(self.np_random.integers(len(STUDY_WORLDS)))]
        world_seed = options.get("world_seed", self.cfg.world_seed)
        if world_seed is None:
            world_seed = int(self.np_random.integers(TRAIN_SEED_LO, TRAIN_SEED_HI))
        replace(self.cfg, scene=scene, world_seed=world_seed)  # validates the options
        self.close()
        self.episode = Episode(scene, int(world_seed), self.cfg.source, self.trial_cfg,
                               simulate_sensor=True if self.render_mode == "rgb_array" else None)
        clearance = self.cfg.nav.robot.circumscribed_radius
        self._potential = episode_potential(self.cfg.progress, self.episode, clearance)
        self._distance = self._potential(*self.episode.pose[:2])
        self._outcome = None
        self._depth = None
        self._tick_perception()
        return self._observation(), self._info(RewardTerms(0.0, 0.0, 0.0, 0.0))

    def step(self, action):
        if self.episode is None:
            raise RuntimeError("GlassNavEnv.step called before reset")
        ep, cfg = self.episode, self.cfg
        t0 = ep.time
        collision = None
        for k in range(cfg.action_repeat):
            if k:
                self._tick_perception()
            base = self._nav_cmd if cfg.controller == "residual" else None
            collision = ep.advance(to_command(action, cfg, base))
            self._outcome = self._check_end(collision)
            if self._outcome is not None:
                break
        if self._outcome is None:
            self._tick_perception()
        distance = self._potential(*ep.pose[:2])
        terms = RewardTerms(progress=cfg.progress_weight * (self._distance - distance),
                            collision=-cfg.collision_penalty if collision is not None else 0.0,
                            time=-cfg.time_penalty * (ep.time - t0),
                            goal=cfg.goal_reward if self._outcome == "success" else 0.0)
        self._distance = distance
        terminated = self._outcome in ("success", "collision")
        truncated = self._outcome in ("timeout", "gave_up")
        return self._observation(), float(terms.total), bool(terminated), bool(truncated), self._info(terms, collision)

    def render(self):
        if self.render_mode != "rgb_array" or self.episode is None or self.episode.last_observation is None:
            return None

        obs = self.episode.last_observation
        return video_panel(obs.frame.rgb, obs.sensor_depth, self._depth, self.episode.nav.debug(), self.episode.pose)

    def close(self) -> None:
        if self.episode is not None:
            self.episode.close()
            self.episode = None

    # ------------------------------------------------------------------ internals

    def _tick_perception(self) -> None:
        """The start of a control tick: a frame on perception ticks marks the costmap
        (policy mode), or the navigator takes it and decides (residual mode)."""
        ep = self.episode
        depth, K, T = ep.perceive()
        if depth is not None:
            self._depth = depth
        if self.cfg.controller == "residual":
            self._nav_cmd = ep.navigate(depth, K, T)
        elif depth is not None:
            ep.update_costmap(depth, K, T)

    def _check_end(self, collision) -> str | None:
        """The trial's order of outcomes (experiments.study.trial): collision, success,
        the navigator giving up, the time limit."""
        ep = self.episode
        if collision is not None:
            return "collision"
        if ep.nav.status == "succeeded":
            return "success"
        if ep.nav.status == "failed":
            return "gave_up"
        if ep.time >= self.trial_cfg.time_limit:
            return "timeout"
        return None

    def _observation(self) -> dict:
        return observe(self.episode, self._depth, self.cfg, self._nav_cmd)

    def _info(self, terms: RewardTerms, collision=None) -> dict:
        ep = self.episode
        x, y, yaw = ep.pose
        info = {**terms.as_info(), "scene": ep.world.name, "world_seed": int(ep.world.seed),
                "time": float(ep.time), "distance": float(self._distance), "pose": np.array([x, y, yaw]),
                "path_length": float(ep.travelled), "outcome": self._outcome,
                "is_success": self._outcome == "success",
                "collided_with": collision.geom if collision is not None else None}
        if self._nav_cmd is not None:
            info["nav_cmd"] = np.array(self._nav_cmd, dtype=np.float32)
        return info

