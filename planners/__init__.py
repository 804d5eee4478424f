"""Robot-agnostic navigation: depth sources, costmap layers, global planner, controller,
recovery, and the `Navigator` that ties them together. numpy / scipy / scikit-image
only (no MuJoCo, no sim, no worlds), so the same code could drive a real robot."""

from planners.config import (DEFAULT_NAV_PROFILE, NAV_PROFILES, ControllerConfig, CostmapConfig, LocalCostmapConfig,
                             NavConfig, PlannerConfig, RecoveryConfig, RobotConfig, nav_config)
from planners.costmap import CostGrid, LayeredCostmap, inflation_cost
from planners.depth_sources import DepthSource, make_depth_source
from planners.global_planner import plan
from planners.mppi_config import MPPIConfig
from planners.nav2_costmap import Nav2Costmaps
from planners.navigator import Navigator
from planners.types import Command, GridMap, NavDebug, Obs, Pose2D

__all__ = ["DEFAULT_NAV_PROFILE", "NAV_PROFILES", "ControllerConfig", "CostmapConfig", "LocalCostmapConfig",
           "MPPIConfig", "NavConfig", "PlannerConfig", "RecoveryConfig", "RobotConfig", "nav_config", "CostGrid",
           "LayeredCostmap", "Nav2Costmaps", "inflation_cost", "DepthSource", "make_depth_source", "plan",
           "Navigator", "Command", "GridMap", "NavDebug", "Obs", "Pose2D"]
