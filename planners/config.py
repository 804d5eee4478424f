"""Navigation parameters: one frozen, validated dataclass per stage, nested in `NavConfig`.

Names and defaults follow Nav2 (Humble/Jazzy) where Nav2 has the same idea; the
deviations are marked "(Nav2: ...)" with the reason. Derived values (inscribed and
circumscribed radii) are properties, never stored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Callable, Mapping


def _check(obj: object, name: str, lo: float, hi: float, *, lo_open: bool = False, integer: bool = False) -> None:
    value = getattr(obj, name)
    if integer and (not isinstance(value, int) or isinstance(value, bool)):
        raise ValueError(f"{type(obj).__name__}.{name}: {value!r} must be an integer in [{lo}, {hi}]")
    ok = (lo < value if lo_open else lo <= value) and value <= hi
    if not ok or isinstance(value, bool):
        left = "(" if lo_open else "["
        raise ValueError(f"{type(obj).__name__}.{name}: {value!r} is outside the allowed range {left}{lo}, {hi}]")


@dataclass(frozen=True)
class RobotConfig:
    """Rectangular footprint centred on the base (Unitree-Go2-sized) and its limits."""

    footprint_length: float = 0.70  # m, along +x of the base
    footprint_width: float = 0.31  # m
    max_linear_vel: float = 0.5  # m/s (velocity_smoother max_velocity[0])
    max_angular_vel: float = 1.0  # rad/s (Nav2 smoother: 2.0; the Go2 turns slower)
    max_linear_accel: float = 2.5  # m/s^2 (velocity_smoother max_accel[0])
    max_angular_accel: float = 3.2  # rad/s^2 (velocity_smoother max_accel[2])

    def __post_init__(self) -> None:
        for name, hi in (("footprint_length", 5.0), ("footprint_width", 5.0), ("max_linear_vel", 5.0),
                         ("max_angular_vel", 10.0), ("max_linear_accel", 50.0), ("max_angular_accel", 50.0)):
            _check(self, name, 0.0, hi, lo_open=True)

    @property
    def inscribed_radius(self) -> float:
        """m: largest circle inside the footprint (half the width)."""
        return 0.5 * min(self.footprint_length, self.footprint_width)

    @property
    def circumscribed_radius(self) -> float:
        """m: smallest circle around the footprint (half the diagonal)."""
        return 0.5 * math.hypot(self.footprint_length, self.footprint_width)


@dataclass(frozen=True)
class CostmapConfig:
    """Static + obstacle (rolling window) + inflation layers."""

    resolution: float = 0.05  # m per cell
    rolling_window_size: float = 6.0  # m, side of the square obstacle window centred on the robot
    min_obstacle_height: float = 0.05  # m (Nav2: 0.0; floor returns with sensor noise would mark)
    # Nav2's per-source max_obstacle_height defaults to 0.0 and drops every point; the
    # nav2_bringup example sets 2.0, which is used here.
    max_obstacle_height: float = 2.0  # m
    obstacle_max_range: float = 2.5  # m, 3D distance from the sensor for marking
    obstacle_min_range: float = 0.0  # m
    raytrace_max_range: float = 3.0  # m, horizontal length of a clearing ray
    clear_missing_returns: bool = True  # clear along rays with depth 0 (no return)
    pixel_stride: int = 2  # use every n-th pixel in u and v
    inflation_radius: float = 0.70  # m (nav2_bringup value; plugin default 0.55 < circumscribed)
    cost_scaling_factor: float = 3.0  # 1/m (nav2_bringup value; plugin default 10.0)

    def __post_init__(self) -> None:
        _check(self, "resolution", 0.005, 1.0)
        _check(self, "rolling_window_size", 1.0, 100.0)
        _check(self, "min_obstacle_height", -1.0, 10.0)
        _check(self, "max_obstacle_height", self.min_obstacle_height, 10.0, lo_open=True)
        _check(self, "obstacle_max_range", 0.0, 50.0, lo_open=True)
        _check(self, "obstacle_min_range", 0.0, self.obstacle_max_range)
        _check(self, "raytrace_max_range", 0.0, 50.0)
        _check(self, "pixel_stride", 1, 64, integer=True)
        _check(self, "inflation_radius", 0.0, 10.0)
        _check(self, "cost_scaling_factor", 0.0, 100.0, lo_open=True)


@dataclass(frozen=True)
class PlannerConfig:
    """Global planner: Dijkstra on the combined costmap (skimage MCP_Geometric)."""

    expected_planner_frequency: float = 2.0  # Hz, periodic replanning (Nav2 BT RateController: 1.0)
    cost_travel_multiplier: float = 3.0  # traversal cost = 1 + m * cost/252 per metre (Nav2 NavFn-like)
    replan_when_blocked: bool = True  # replan at once if the remaining path crosses cost >= 253

    def __post_init__(self) -> None:
        _check(self, "expected_planner_frequency", 0.0, 100.0, lo_open=True)
        _check(self, "cost_travel_multiplier", 0.0, 1000.0)


@dataclass(frozen=True)
class ControllerConfig:
    """Regulated Pure Pursuit (nav2_regulated_pure_pursuit_controller defaults)."""

    desired_linear_vel: float = 0.5
    lookahead_dist: float = 0.6
    min_lookahead_dist: float = 0.3
    max_lookahead_dist: float = 0.9
    lookahead_time: float = 1.5  # s
    use_velocity_scaled_lookahead_dist: bool = True  # (Nav2: false; the issue asks for scaling)
    rotate_to_heading_angular_vel: float = 1.8  # rad/s, then capped by RobotConfig.max_angular_vel
    use_rotate_to_heading: bool = True
    rotate_to_heading_min_angle: float = 0.785  # rad
    min_approach_linear_velocity: float = 0.05
    approach_velocity_scaling_dist: float = 0.6
    use_collision_detection: bool = True
    max_allowed_time_to_collision_up_to_carrot: float = 1.0  # s
    use_regulated_linear_velocity_scaling: bool = True
    use_cost_regulated_linear_velocity_scaling: bool = True
    regulated_linear_scaling_min_radius: float = 0.90
    regulated_linear_scaling_min_speed: float = 0.25
    cost_scaling_dist: float = 0.6
    cost_scaling_gain: float = 1.0
    controller_frequency: float = 20.0  # Hz; used only for the first step's dt

    def __post_init__(self) -> None:
        _check(self, "desired_linear_vel", 0.0, 5.0, lo_open=True)
        _check(self, "min_lookahead_dist", 0.0, 10.0, lo_open=True)
        _check(self, "max_lookahead_dist", self.min_lookahead_dist, 10.0)
        _check(self, "lookahead_dist", self.min_lookahead_dist, self.max_lookahead_dist)
        _check(self, "lookahead_time", 0.0, 10.0, lo_open=True)
        _check(self, "rotate_to_heading_angular_vel", 0.0, 10.0, lo_open=True)
        _check(self, "rotate_to_heading_min_angle", 0.0, math.pi)
        _check(self, "min_approach_linear_velocity", 0.0, self.desired_linear_vel)
        _check(self, "approach_velocity_scaling_dist", 0.0, 10.0)
        _check(self, "max_allowed_time_to_collision_up_to_carrot", 0.0, 10.0)
        _check(self, "regulated_linear_scaling_min_radius", 0.0, 100.0)
        _check(self, "regulated_linear_scaling_min_speed", 0.0, self.desired_linear_vel)
        _check(self, "cost_scaling_dist", 0.0, 10.0, lo_open=True)
        _check(self, "cost_scaling_gain", 0.0, 10.0)
        _check(self, "controller_frequency", 0.0, 1000.0, lo_open=True)


@dataclass(frozen=True)
class RecoveryConfig:
    """Nav2's default behaviour tree recoveries, run round-robin, bounded."""

    number_of_retries: int = 6
    spin_dist: float = 1.57  # rad
    max_rotational_vel: float = 1.0  # rad/s (spin behaviour)
    min_rotational_vel: float = 0.4
    rotational_acc_lim: float = 3.2
    wait_duration: float = 5.0  # s
    backup_dist: float = 0.30  # m
    backup_speed: float = 0.15  # m/s
    simulate_ahead_time: float = 2.0  # s, collision look-ahead of spin/back-up
    time_allowance: float = 10.0  # s, per behaviour
    required_movement_radius: float = 0.5  # m, progress checker
    movement_time_allowance: float = 10.0  # s, progress checker

    def __post_init__(self) -> None:
        _check(self, "number_of_retries", 0, 1000, integer=True)
        _check(self, "spin_dist", 0.0, 4 * math.pi)
        _check(self, "max_rotational_vel", 0.0, 10.0, lo_open=True)
        _check(self, "min_rotational_vel", 0.0, self.max_rotational_vel)
        _check(self, "rotational_acc_lim", 0.0, 100.0, lo_open=True)
        _check(self, "wait_duration", 0.0, 600.0)
        _check(self, "backup_dist", 0.0, 10.0)
        _check(self, "backup_speed", 0.0, 5.0, lo_open=True)
        _check(self, "simulate_ahead_time", 0.0, 10.0)
        _check(self, "time_allowance", 0.0, 600.0, lo_open=True)
        _check(self, "required_movement_radius", 0.0, 10.0)
        _check(self, "movement_time_allowance", 0.0, 600.0, lo_open=True)


@dataclass(frozen=True)
class NavConfig:
    """The whole stack. `NavConfig()` gives the defaults; sections are replaced whole,
    e.g. `NavConfig(costmap=CostmapConfig(pixel_stride=4))`."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    costmap: CostmapConfig = field(default_factory=CostmapConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    xy_goal_tolerance: float = 0.25  # m (SimpleGoalChecker)

    def __post_init__(self) -> None:
        for f, kind in (("robot", RobotConfig), ("costmap", CostmapConfig), ("planner", PlannerConfig),
                        ("controller", ControllerConfig), ("recovery", RecoveryConfig)):
            if not isinstance(getattr(self, f), kind):
                raise ValueError(f"NavConfig.{f}: expected {kind.__name__}, got {type(getattr(self, f)).__name__}")
        _check(self, "xy_goal_tolerance", 0.0, 10.0, lo_open=True)
        if self.controller.desired_linear_vel > self.robot.max_linear_vel:
            raise ValueError(f"ControllerConfig.desired_linear_vel: {self.controller.desired_linear_vel} exceeds "
                             f"RobotConfig.max_linear_vel {self.robot.max_linear_vel}")

    def to_dict(self) -> dict:
        """Plain nested dict (JSON-serialisable) of every parameter."""
        out: dict = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = {g.name: getattr(v, g.name) for g in fields(v)} if hasattr(v, "__dataclass_fields__") else v
        return out


def _legacy() -> NavConfig:
    """The stack as the studies up to the Nav2 profile ran it (one rolling window, 2 Hz
    replanning, clearing by missing returns, velocity-scaled lookahead)."""
    return NavConfig()


# profile name -> factory of its NavConfig
NAV_PROFILES: dict[str, Callable[[], NavConfig]] = {"legacy": _legacy}
DEFAULT_NAV_PROFILE = "legacy"


def nav_config(profile: str = DEFAULT_NAV_PROFILE, overrides: Mapping[str, float | bool] | None = None) -> NavConfig:
    """A profile's NavConfig with `overrides` applied.

    Keys are `section.field` (`costmap.min_obstacle_height`) or a field name that only one
    section has (`min_obstacle_height`), or a top-level field (`xy_goal_tolerance`).
    Raises ValueError naming an unknown profile or key (with the valid ones) or a bad value.
    """
    if profile not in NAV_PROFILES:
        raise ValueError(f"unknown navigation profile {profile!r}; expected one of {sorted(NAV_PROFILES)}")
    cfg = NAV_PROFILES[profile]()
    by_section: dict[str, dict] = {}
    top: dict = {}
    for key, value in (overrides or {}).items():
        section, name = _resolve_key(cfg, key)
        current = getattr(cfg if section is None else getattr(cfg, section), name)
        if type(current) is int and isinstance(value, float) and value.is_integer():
            value = int(value)  # command-line numbers arrive as floats
        if section is None:
            top[name] = value
        else:
            by_section.setdefault(section, {})[name] = value
    changes = {s: replace(getattr(cfg, s), **kv) for s, kv in by_section.items()}
    return replace(cfg, **changes, **top)


def _resolve_key(cfg: NavConfig, key: str) -> tuple[str | None, str]:
    sections = {f.name: getattr(cfg, f.name) for f in fields(cfg) if hasattr(getattr(cfg, f.name), "__dataclass_fields__")}
    top = [f.name for f in fields(cfg) if f.name not in sections]
    valid = sorted(f"{s}.{g.name}" for s, v in sections.items() for g in fields(v)) + top
    section, dot, name = key.rpartition(".")
    if dot:
        if section in sections and name in {g.name for g in fields(sections[section])}:
            return section, name
        raise ValueError(f"unknown navigation parameter {key!r}; expected one of {valid}")
    if key in top:
        return None, key
    owners = [s for s, v in sections.items() if key in {g.name for g in fields(v)}]
    if len(owners) == 1:
        return owners[0], key
    if owners:
        raise ValueError(f"navigation parameter {key!r} is ambiguous; use one of {[f'{s}.{key}' for s in owners]}")
    raise ValueError(f"unknown navigation parameter {key!r}; expected one of {valid}")
