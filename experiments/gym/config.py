"""The environment's configuration: one frozen, validated dataclass; `gym.make` kwargs map onto it."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Literal

from planners.config import NavConfig, nav_config
from experiments.study.trial import TrialConfig

# Scenes with a start pose and a goal (the study scenes and the bare variant).
ENV_SCENES: tuple[str, ...] = ("glass_door", "glass_partition", "glass_obstacles", "glass_obstacles_bare")
CONTROLLERS: tuple[str, ...] = ("policy", "residual")
PROGRESS: tuple[str, ...] = ("geodesic", "euclidean")
# World seeds drawn for training start here, far above the study's (base_seed * 100000 + trial
# for base seeds < 100), so a policy is never evaluated on a world it was trained on.
TRAIN_SEED_LO = 10_000_000
TRAIN_SEED_HI = 2**31 - 1


def _range(obj, name: str, lo: float, hi: float, *, integer: bool = False) -> None:
    value = getattr(obj, name)
    bad_type = (isinstance(value, bool) or not isinstance(value, (int, float))
                or (integer and not isinstance(value, int)))
    if bad_type or not (lo <= value <= hi) or (isinstance(value, float) and not math.isfinite(value)):
        kind = "an integer" if integer else "a number"
        raise ValueError(f"GlassNavConfig.{name}: {value!r} must be {kind} in [{lo}, {hi}]")


def _choice(obj, name: str, allowed: tuple[str, ...]) -> None:
    value = getattr(obj, name)
    if value not in allowed:
        raise ValueError(f"GlassNavConfig.{name}: {value!r} is not one of {list(allowed)}")


@dataclass(frozen=True)
class GlassNavConfig:
    """Everything a `GlassNavEnv` depends on. Metres, seconds (simulated), radians.

    Attributes:
        scene: one of ENV_SCENES, or None to draw a study scene per reset from `np_random`.
        world_seed: the world of every reset, or None to draw one per reset from `np_random`
            in [TRAIN_SEED_LO, TRAIN_SEED_HI) (`reset(options={"world_seed": n})` overrides).
        source: depth-source spec (sensor, oracle, student:MODEL.onnx, custom:...).
        sensor: depth-sensor preset of the robot camera.
        width, height, fovy_deg: robot camera.
        time_limit: simulated seconds before `truncated`.
        control_rate, perception_rate: Hz, as in the study's TrialConfig.
        action_repeat: control ticks per `step` (the action is held for all of them).
        controller: "policy" (the action is the command) or "residual" (the action is added to
            the navigator's command; a zero action is the classical stack itself).
        normalized_actions: action space [-1, 1]^2 mapped linearly to the robot limits
            (what stable-baselines3 wants) instead of physical (m/s, rad/s).
        reverse: allow vx < 0; False limits the command to 0 <= vx (forward and turning,
            as many navigation policies are; the navigator's own back-up in residual mode too).
        include_rgb, include_depth, include_costmap: observation keys besides `goal`.
        costmap_size: cells of the square egocentric costmap crop; costmap_resolution: m per cell.
        progress: "geodesic" (shortest-path distance to the goal around every obstacle,
            glass included, keeping the robot's circumscribed radius clear; the reward's
            potential only, never observed) or "euclidean".
        progress_weight: reward per metre of progress; collision_penalty: reward lost on a
            collision; time_penalty: reward lost per simulated second; goal_reward: on success.
        nav: the navigation stack (goal checker, costmap, robot limits); default the
            study's default profile (`planners.config.nav_config()`).
    """

    scene: str | None = None
    world_seed: int | None = None
    source: str = "sensor"
    # the study's camera, sensor and rates unless told otherwise
    sensor: str = TrialConfig.sensor
    width: int = TrialConfig.width
    height: int = TrialConfig.height
    fovy_deg: float = TrialConfig.fovy_deg
    time_limit: float = TrialConfig.time_limit
    control_rate: float = TrialConfig.control_rate
    perception_rate: float = TrialConfig.perception_rate
    action_repeat: int = 1
    controller: Literal["policy", "residual"] = "policy"
    normalized_actions: bool = False
    reverse: bool = True
    include_rgb: bool = False
    include_depth: bool = False
    include_costmap: bool = True
    costmap_size: int = 64
    costmap_resolution: float = 0.1
    progress: Literal["geodesic", "euclidean"] = "geodesic"
    progress_weight: float = 1.0
    collision_penalty: float = 5.0
    time_penalty: float = 0.05
    goal_reward: float = 2.5
    nav: NavConfig = field(default_factory=nav_config)

    def __post_init__(self) -> None:
        if self.scene is not None:
            _choice(self, "scene", ENV_SCENES)
        if self.world_seed is not None:
            _range(self, "world_seed", 0, TRAIN_SEED_HI, integer=True)
        if not isinstance(self.source, str) or not self.source:
            raise ValueError(f"GlassNavConfig.source: {self.source!r} must be a depth-source spec string")
        _range(self, "width", 16, 1280, integer=True)
        _range(self, "height", 16, 960, integer=True)
        _range(self, "fovy_deg", 10.0, 150.0)
        _range(self, "action_repeat", 1, 100, integer=True)
        _choice(self, "controller", CONTROLLERS)
        _choice(self, "progress", PROGRESS)
        for flag in ("normalized_actions", "reverse", "include_rgb", "include_depth", "include_costmap"):
            if not isinstance(getattr(self, flag), bool):
                raise ValueError(f"GlassNavConfig.{flag}: {getattr(self, flag)!r} must be True or False")
        _range(self, "costmap_size", 8, 512, integer=True)
        _range(self, "costmap_resolution", 0.01, 1.0)
        for name in ("progress_weight", "collision_penalty", "time_penalty", "goal_reward"):
            _range(self, name, 0.0, 1e6)
        if not isinstance(self.nav, NavConfig):
            raise ValueError(f"GlassNavConfig.nav: expected planners.config.NavConfig, got {type(self.nav).__name__}")
        self.trial_config()  # TrialConfig validates time_limit and the rates, and the sensor preset

    def trial_config(self):
        """The study's TrialConfig with this camera, sensor, rates, time limit and stack."""

        cfg = TrialConfig(sensor=self.sensor, width=self.width, height=self.height, fovy_deg=self.fovy_deg,
                          time_limit=self.time_limit, control_rate=self.control_rate,
                          perception_rate=self.perception_rate, nav=self.nav)
        cfg.sensor_config()
        return cfg

    def to_dict(self) -> dict:
        """JSON-serialisable fields (the stack as NavConfig.to_dict())."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "nav"}
        out["nav"] = self.nav.to_dict()
        return out

    def kwargs(self) -> dict:
        """The fields as `gym.make` / `GlassNavEnv` keywords (the NavConfig object kept as is)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_kwargs(cls, **kwargs) -> "GlassNavConfig":
        """`GlassNavConfig(**kwargs)`, with an unknown key a ValueError listing the valid ones."""
        valid = [f.name for f in fields(cls)]
        for key in kwargs:
            if key not in valid:
                raise ValueError(f"GlassNavEnv: unknown argument {key!r}; expected some of {valid}")
        return cls(**kwargs)

    @classmethod
    def from_dict(cls, data: dict, nav: NavConfig | None = None) -> "GlassNavConfig":
        """Inverse of `to_dict` (a policy's saved environment) on the stack `nav` (default
        the study's default profile). The stack is the evaluation's; only the robot limits, which scale the
        actions, must equal the saved ones (ValueError naming the field otherwise)."""
        data = dict(data)
        saved = data.pop("nav", None) or {}
        nav = nav or nav_config()
        for name, value in (saved.get("robot") or {}).items():
            current = getattr(nav.robot, name, None)
            if current != value:
                raise ValueError(f"GlassNavConfig.nav.robot.{name}: the policy was trained with {value!r}, "
                                 f"this stack has {current!r}")
        return cls.from_kwargs(**data, nav=nav)
