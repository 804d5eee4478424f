"""Parameters of the sampling local controller (planners/mppi.py), named after Nav2's
MPPI controller (nav2_mppi_controller, Jazzy). Values are the plugin defaults, or the
nav2_bringup / README example configuration where it differs (marked "bringup").

Optimizer fields keep Nav2's names; a critic's parameter is `<critic>_<nav2 name>`
with the critic in snake case (`path_align_offset_from_furthest` is
`PathAlignCritic.offset_from_furthest`) and `<critic>_weight` for its `cost_weight`.
Every critic's `cost_power` is Nav2's default 1. The GoalAngleCritic is not used: a
testbed goal is a position without a heading.
"""

from __future__ import annotations

from dataclasses import dataclass

from planners.checks import check_bool, check_range


@dataclass(frozen=True)
class MPPIConfig:
    """Model predictive path integral control on the local costmap (DiffDrive model)."""

    # --- optimizer (Optimizer::getParams)
    batch_size: int = 1000  # sampled trajectories per iteration (bringup: 2000)
    time_steps: int = 56  # points per trajectory
    model_dt: float = 0.05  # s between trajectory points (2.8 s horizon)
    iteration_count: int = 1
    temperature: float = 0.3  # softmax selectiveness over trajectory costs
    gamma: float = 0.015  # control-cost trade-off (smoothness vs low energy)
    vx_std: float = 0.2  # m/s, sampling std of vx
    wz_std: float = 0.4  # rad/s, sampling std of wz
    vx_max: float = 0.5  # m/s; the model also honours RobotConfig's smoother limits
    vx_min: float = -0.35  # m/s
    wz_max: float = 1.9  # rad/s (capped by RobotConfig.max_angular_vel)
    ax_max: float = 3.0  # m/s^2 (capped by RobotConfig.max_linear_accel)
    ax_min: float = -3.0  # m/s^2
    az_max: float = 3.5  # rad/s^2 (capped by RobotConfig.max_angular_accel)
    retry_attempt_limit: int = 1  # soft resets when every trajectory collides, then failure
    regenerate_noises: bool = False  # False: one noise draw at construction and reset (Nav2 default)
    prune_distance: float = 1.7  # m, the global path is cut this far from the robot (bringup)
    # --- ConstraintCritic
    constraint_weight: float = 4.0
    # --- CostCritic (bringup values; the plugin defaults differ where noted)
    cost_weight: float = 3.81  # divided by 254 inside, as Nav2 does
    cost_critical_cost: float = 300.0
    cost_near_collision_cost: float = 253.0
    cost_collision_cost: float = 1_000_000.0
    cost_near_goal_distance: float = 1.0  # m (plugin default 0.5)
    cost_consider_footprint: bool = True  # (plugin default false)
    cost_trajectory_point_step: int = 2
    # --- GoalCritic
    goal_weight: float = 5.0
    goal_threshold_to_consider: float = 1.4  # m
    # --- PathAlignCritic (bringup; plugin weight 10.0, occupancy ratio 0.07)
    path_align_weight: float = 14.0
    path_align_max_path_occupancy_ratio: float = 0.05
    path_align_trajectory_point_step: int = 4
    path_align_threshold_to_consider: float = 0.5  # m of local path
    path_align_offset_from_furthest: int = 20  # path points
    path_align_occupancy_check_min_distance: float = 2.0  # m
    # --- PathFollowCritic (bringup offset 5; plugin 6)
    path_follow_weight: float = 5.0
    path_follow_offset_from_furthest: int = 5
    path_follow_threshold_to_consider: float = 1.4  # m
    # --- PathAngleCritic, forward preference (bringup; plugin weight 2.2, angle 0.785)
    path_angle_weight: float = 2.0
    path_angle_offset_from_furthest: int = 4
    path_angle_threshold_to_consider: float = 0.5  # m
    path_angle_max_angle_to_furthest: float = 1.0  # rad
    # --- PreferForwardCritic
    prefer_forward_weight: float = 5.0
    prefer_forward_threshold_to_consider: float = 0.5  # m

    def __post_init__(self) -> None:
        for name, lo, hi in (("batch_size", 1, 100_000), ("time_steps", 2, 1000), ("iteration_count", 1, 100),
                             ("retry_attempt_limit", 0, 100), ("cost_trajectory_point_step", 1, 100),
                             ("path_align_trajectory_point_step", 1, 100),
                             ("path_align_offset_from_furthest", 0, 10_000),
                             ("path_follow_offset_from_furthest", 0, 10_000),
                             ("path_angle_offset_from_furthest", 0, 10_000)):
            check_range(self, name, lo, hi, integer=True)
        for name, hi in (("model_dt", 1.0), ("temperature", 1e6), ("vx_max", 10.0), ("wz_max", 20.0),
                         ("ax_max", 100.0), ("az_max", 100.0), ("prune_distance", 100.0)):
            check_range(self, name, 0.0, hi, lo_open=True)
        for name, hi in (("gamma", 1e6), ("vx_std", 10.0), ("wz_std", 20.0), ("constraint_weight", 1e6),
                         ("cost_weight", 1e6), ("cost_critical_cost", 1e9), ("cost_near_collision_cost", 255.0),
                         ("cost_collision_cost", 1e12), ("cost_near_goal_distance", 100.0), ("goal_weight", 1e6),
                         ("goal_threshold_to_consider", 100.0), ("path_align_weight", 1e6),
                         ("path_align_max_path_occupancy_ratio", 1.0), ("path_align_threshold_to_consider", 100.0),
                         ("path_align_occupancy_check_min_distance", 100.0), ("path_follow_weight", 1e6),
                         ("path_follow_threshold_to_consider", 100.0), ("path_angle_weight", 1e6),
                         ("path_angle_threshold_to_consider", 100.0), ("path_angle_max_angle_to_furthest", 3.1416),
                         ("prefer_forward_weight", 1e6), ("prefer_forward_threshold_to_consider", 100.0)):
            check_range(self, name, 0.0, hi)
        check_range(self, "vx_min", -10.0, self.vx_max)
        check_range(self, "ax_min", -100.0, 0.0)
        check_bool(self, "regenerate_noises")
        check_bool(self, "cost_consider_footprint")
