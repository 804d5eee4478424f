"""Navigation parameters: one frozen, validated dataclass per stage, nested in `NavConfig`.

Names and defaults follow Nav2 (Humble/Jazzy) where Nav2 has the same idea; the
deviations are marked "(Nav2: ...)" with the reason. Derived values (inscribed and
circumscribed radii) are properties, never stored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Callable, Mapping

from planners.checks import check_bool, check_range as _check
from planners.mppi_config import MPPIConfig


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
    """The planner's costmap: static + obstacle + inflation layers.

    With `LocalCostmapConfig.enabled` off (the legacy layout) it is a single costmap whose
    obstacle layer is a rolling window, and it feeds the controller as well. With it on it
    is Nav2's global costmap: the static map's extent, kept over the trial, updated at
    `update_frequency`; its height band, ranges and clearing rules also apply to the local
    costmap's voxel layer.
    """

    resolution: float = 0.05  # m per cell
    rolling_window_size: float = 6.0  # m, side of the legacy square obstacle window centred on the robot
    min_obstacle_height: float = 0.05  # m (Nav2: 0.0; floor returns with sensor noise would mark)
    # Nav2's per-source max_obstacle_height defaults to 0.0 and drops every point; the
    # nav2_bringup example sets 2.0, which is used here.
    max_obstacle_height: float = 2.0  # m
    obstacle_max_range: float = 2.5  # m, 3D distance from the sensor for marking
    obstacle_min_range: float = 0.0  # m
    raytrace_max_range: float = 3.0  # m, horizontal length of a clearing ray
    clear_missing_returns: bool = True  # rays with no return (0 / non-finite) clear out to raytrace_max_range
    # Rays to returns outside [min, max]_obstacle_height (the floor) clear up to where they
    # leave the band. Nav2's ObservationBuffer drops such points before clearing: False.
    clear_out_of_band: bool = True
    footprint_clearing_enabled: bool = False  # free the cells under the footprint every update
    update_frequency: float = 0.0  # Hz of global costmap updates (two-costmap layout); 0 = every frame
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
        for name in ("clear_missing_returns", "clear_out_of_band", "footprint_clearing_enabled"):
            check_bool(self, name)
        _check(self, "update_frequency", 0.0, 1000.0)
        _check(self, "pixel_stride", 1, 64, integer=True)
        _check(self, "inflation_radius", 0.0, 10.0)
        _check(self, "cost_scaling_factor", 0.0, 100.0, lo_open=True)


@dataclass(frozen=True)
class LocalCostmapConfig:
    """Nav2's local costmap: a rolling window with a VoxelLayer and inflation, feeding the
    controller (nav2_costmap_2d VoxelLayer semantics: a column marks when more than
    `mark_threshold` of its voxels are marked; a clearing ray frees a cell when at most
    `mark_threshold` voxels stay marked and at most `unknown_threshold` stay unknown).
    Height band, ranges, clearing rules, footprint clearing and inflation come from
    `CostmapConfig`. Off: the legacy single costmap serves both planner and controller."""

    enabled: bool = False
    rolling_window_size: float = 3.0  # m, local_costmap width = height
    update_frequency: float = 5.0  # Hz; 0 = every frame
    origin_z: float = 0.0  # m, bottom of the voxel grid
    z_resolution: float = 0.05  # m per voxel
    z_voxels: int = 16  # voxels per column (at most 16, as Nav2's 32-bit columns)
    mark_threshold: int = 0
    unknown_threshold: int = 15  # before Nav2 adds 16 - z_voxels

    def __post_init__(self) -> None:
        check_bool(self, "enabled")
        _check(self, "rolling_window_size", 0.5, 100.0)
        _check(self, "update_frequency", 0.0, 1000.0)
        _check(self, "origin_z", -10.0, 10.0)
        _check(self, "z_resolution", 0.005, 1.0)
        _check(self, "z_voxels", 1, 16, integer=True)
        _check(self, "mark_threshold", 0, 16, integer=True)
        _check(self, "unknown_threshold", 0, 16, integer=True)


@dataclass(frozen=True)
class PlannerConfig:
    """Global planner: Dijkstra on the combined costmap (skimage MCP_Geometric)."""

    # The rate the path is recomputed at (the BT's RateController; Nav2's planner_server
    # `expected_planner_frequency` is only a warning threshold).
    replan_frequency: float = 2.0  # Hz (Nav2 default tree: 1.0)
    cost_travel_multiplier: float = 3.0  # traversal cost = 1 + m * cost/252 per metre
    replan_when_blocked: bool = True  # replan at once if the remaining path crosses cost >= 253

    def __post_init__(self) -> None:
        _check(self, "replan_frequency", 0.0, 100.0, lo_open=True)
        _check(self, "cost_travel_multiplier", 0.0, 1000.0)
        check_bool(self, "replan_when_blocked")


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
        for name in ("use_velocity_scaled_lookahead_dist", "use_rotate_to_heading", "use_collision_detection",
                     "use_regulated_linear_velocity_scaling", "use_cost_regulated_linear_velocity_scaling"):
            check_bool(self, name)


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


# local controller name -> what it is (planners.navigator maps the name to its class)
LOCAL_CONTROLLERS = {"rpp": "Regulated Pure Pursuit (ControllerConfig)", "mppi": "sampling MPPI (MPPIConfig)"}


@dataclass(frozen=True)
class NavConfig:
    """The whole stack. `NavConfig()` gives the defaults (the "legacy" profile); sections are
    replaced whole, e.g. `NavConfig(costmap=CostmapConfig(pixel_stride=4))`, or use
    `nav_config(profile, overrides)`."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    costmap: CostmapConfig = field(default_factory=CostmapConfig)
    local_costmap: LocalCostmapConfig = field(default_factory=LocalCostmapConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    mppi: MPPIConfig = field(default_factory=MPPIConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    local_controller: str = "rpp"  # a key of LOCAL_CONTROLLERS
    xy_goal_tolerance: float = 0.25  # m (SimpleGoalChecker)

    def __post_init__(self) -> None:
        for f, kind in (("robot", RobotConfig), ("costmap", CostmapConfig), ("local_costmap", LocalCostmapConfig),
                        ("planner", PlannerConfig), ("controller", ControllerConfig), ("mppi", MPPIConfig),
                        ("recovery", RecoveryConfig)):
            if not isinstance(getattr(self, f), kind):
                raise ValueError(f"NavConfig.{f}: expected {kind.__name__}, got {type(getattr(self, f)).__name__}")
        if self.local_controller not in LOCAL_CONTROLLERS:
            raise ValueError(f"NavConfig.local_controller: {self.local_controller!r} is unknown; "
                             f"expected one of {sorted(LOCAL_CONTROLLERS)}")
        _check(self, "xy_goal_tolerance", 0.0, 10.0, lo_open=True)
        if self.controller.desired_linear_vel > self.robot.max_linear_vel:
            raise ValueError(f"ControllerConfig.desired_linear_vel: {self.controller.desired_linear_vel} exceeds "
                             f"RobotConfig.max_linear_vel {self.robot.max_linear_vel}")
        if not self.local_costmap.enabled and self.costmap.update_frequency != 0.0:
            raise ValueError(f"CostmapConfig.update_frequency: {self.costmap.update_frequency} needs "
                             "local_costmap.enabled (the legacy single costmap updates on every frame); use 0")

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


def _nav2() -> NavConfig:
    """Nav2's defaults and semantics (Humble/Jazzy nav2_bringup, plugin defaults, the default
    behaviour tree navigate_to_pose_w_replanning_and_recovery.xml). Each value names the Nav2
    parameter it mirrors; what is not set here is already the Nav2 default in NavConfig()."""
    base = NavConfig()
    costmap = replace(
        base.costmap,
        # ObservationBuffer::bufferCloud keeps min_obstacle_height <= z <= max_obstacle_height
        # (NaN fails both) for marking AND clearing: no clearing by missing or floor returns.
        clear_missing_returns=False,
        clear_out_of_band=False,
        footprint_clearing_enabled=True,  # ObstacleLayer/VoxelLayer footprint_clearing_enabled: true
        update_frequency=1.0,  # global_costmap.update_frequency: 1.0 (bringup)
        # kept from CostmapConfig(): resolution 0.05 (resolution), max_obstacle_height 2.0 and
        # obstacle_max_range 2.5 / raytrace_max_range 3.0 (bringup scan source), inflation
        # 0.70 m / 3.0 (bringup inflation_layer), min_obstacle_height 0.05 (Nav2 0.0 is a
        # laser-scan default; a depth camera sees the floor, see the sensitivity table).
    )
    local = replace(
        base.local_costmap,
        enabled=True,  # local_costmap (voxel_layer + inflation_layer) for the controller, global for the planner
        rolling_window_size=3.0,  # local_costmap width: 3, height: 3, rolling_window: true
        update_frequency=5.0,  # local_costmap.update_frequency: 5.0
        origin_z=0.0,  # voxel_layer.origin_z: 0.0
        z_resolution=0.05,  # voxel_layer.z_resolution: 0.05
        z_voxels=16,  # voxel_layer.z_voxels: 16
        mark_threshold=0,  # voxel_layer.mark_threshold: 0
        unknown_threshold=15,  # VoxelLayer unknown_threshold default 15
    )
    planner = replace(
        base.planner,
        replan_frequency=1.0,  # <RateController hz="1.0"> around ComputePathToPose
        replan_when_blocked=False,  # the default tree has no IsPathValid check
        cost_travel_multiplier=0.8 * 252 / 50,  # NavFn: cell cost COST_NEUTRAL 50 + COST_FACTOR 0.8 * c
    )
    controller = replace(
        base.controller,
        use_velocity_scaled_lookahead_dist=False,  # RPP use_velocity_scaled_lookahead_dist: false
        lookahead_dist=0.6,  # RPP lookahead_dist: 0.6
    )
    recovery = replace(base.recovery, backup_speed=0.05)  # <BackUp backup_dist="0.30" backup_speed="0.05"/>
    return replace(base, costmap=costmap, local_costmap=local, planner=planner, controller=controller,
                   recovery=recovery)


# profile name -> factory of its NavConfig. "nav2" is the default since its oracle row held
# (>= 95% on every scene); "legacy" keeps the earlier studies reproducible.
NAV_PROFILES: dict[str, Callable[[], NavConfig]] = {"legacy": _legacy, "nav2": _nav2}
DEFAULT_NAV_PROFILE = "nav2"


def nav_config(profile: str = DEFAULT_NAV_PROFILE,
               overrides: Mapping[str, float | bool | str] | None = None) -> NavConfig:
    """A profile's NavConfig with `overrides` applied.

    Keys are `section.field` (`costmap.min_obstacle_height`) or a field name that only one
    section has (`min_obstacle_height`), or a top-level field (`local_controller`).
    Raises ValueError naming an unknown profile or key (with the valid ones), a value of the
    wrong kind (a number for a switch, ...) or a bad value.
    """
    if profile not in NAV_PROFILES:
        raise ValueError(f"unknown navigation profile {profile!r}; expected one of {sorted(NAV_PROFILES)}")
    cfg = NAV_PROFILES[profile]()
    by_section: dict[str, dict] = {}
    top: dict = {}
    for key, value in (overrides or {}).items():
        section, name = _resolve_key(cfg, key)
        current = getattr(cfg if section is None else getattr(cfg, section), name)
        value = _coerce(key, current, value)
        if section is None:
            top[name] = value
        else:
            by_section.setdefault(section, {})[name] = value
    changes = {s: replace(getattr(cfg, s), **kv) for s, kv in by_section.items()}
    return replace(cfg, **changes, **top)


def _coerce(key: str, current: object, value: object) -> object:
    """`value` as the type of the field's `current` value; ValueError if it is of another kind."""
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise ValueError(f"navigation parameter {key!r}: {value!r} must be true or false")
        return value
    if isinstance(current, str):
        if not isinstance(value, str):
            raise ValueError(f"navigation parameter {key!r}: {value!r} must be a name")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"navigation parameter {key!r}: {value!r} must be a number")
    if type(current) is int and isinstance(value, float) and value.is_integer():
        return int(value)  # command-line numbers arrive as floats
    if isinstance(current, float):
        return float(value)
    return value


def _resolve_key(cfg: NavConfig, key: str) -> tuple[str | None, str]:
    sections = {f.name: getattr(cfg, f.name) for f in fields(cfg)
                if hasattr(getattr(cfg, f.name), "__dataclass_fields__")}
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
