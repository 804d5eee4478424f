"""The `nav2` navigation profile on hand-built clouds and a pure-numpy world: Nav2's
observation filtering (height band before marking and clearing), the 2D obstacle layer,
the voxel layer, footprint clearing, the two costmaps and their cadence, the sampling
controller, seeded determinism, the profile's values and the bench."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planners import GridMap, NavConfig, Navigator, nav_config
from planners.config import DEFAULT_NAV_PROFILE, LOCAL_CONTROLLERS, CostmapConfig
from planners.controller import RegulatedPurePursuit
from planners.costmap import CostGrid, inflate
from planners.mppi import MPPIController
from planners.mppi_config import MPPIConfig
from planners.nav2_costmap import Nav2Costmaps
from planners.navigator import CONTROLLERS
from planners.obstacle_layer import Nav2ObstacleLayer, ObstacleLayer
from planners.observation import cloud_observation, make_observation
from planners.raytrace import bresenham, footprint_cells
from planners.types import FREE_SPACE, LETHAL_OBSTACLE, NO_INFORMATION, Command, Pose2D
from planners.voxel_layer import VoxelLayer
from test_navigator import GOAL, K, START, H, W, World2D, run, wall_world

NAV2 = nav_config("nav2")
O = (1.02, 2.52, 0.30)  # sensor over global cell (row 50, col 20)
S = (2.02, 2.52, 0.325)  # sensor in the local window around (2.0, 2.5): voxel (row 30, col 30, level 6)


def obs(origin, *points, cfg: CostmapConfig = NAV2.costmap):
    return cloud_observation(np.array(origin), np.array(points, float).reshape(-1, 3), cfg)


def global_layer(cfg: CostmapConfig = NAV2.costmap) -> Nav2ObstacleLayer:
    return Nav2ObstacleLayer(cfg, (100, 100), (0.0, 0.0))


def local_layer(**kw) -> VoxelLayer:
    layer = VoxelLayer(NAV2.costmap, replace(NAV2.local_costmap, **kw), (0.0, 0.0))
    layer.recentre(2.0, 2.5)  # window origin (0.5, 1.0), 60 x 60 cells
    return layer


def level_camera(x, y, z=0.30) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)
    T[:3, 3] = (x, y, z)
    return T


# ------------------------------------------------------------------ observation filtering

@pytest.mark.parametrize("point", [(2.52, 2.52, 0.0), (2.52, 2.52, 0.04), (2.52, 2.52, 2.1), (np.nan,) * 3])
def test_out_of_band_point_or_missing_return_clears_nothing(point):
    o = obs(O, point)
    assert len(o.clear) == 0 and len(o.mark) == 0
    ob = global_layer()
    ob.grid[50, 35] = True  # a phantom on the point's ray
    ob.update(o)
    assert ob.grid[50, 35] and ob.grid.sum() == 1
    vox = local_layer()
    vox.marked[30, 40, 6], vox.unknown[30, 40, 6], vox.costs[30, 40] = True, False, LETHAL_OBSTACLE
    vox.update(obs(S, (point[0] + 1.0, point[1], point[2])))
    assert vox.lethal[30, 40] and vox.lethal.sum() == 1
    if np.isfinite(point[0]):  # the legacy rule: every valid return clears along its ray
        legacy = global_layer(nav_config("legacy").costmap)
        legacy.grid[50, 35] = True
        legacy.update(obs(O, point, cfg=legacy.cfg))
        assert not legacy.grid[50, 35]


def test_depth_frame_without_returns_or_with_floor_only_clears_nothing():
    cam = level_camera(1.0, 2.5)
    missing = np.zeros((H, W), np.float32)
    floor = np.zeros((H, W), np.float32)
    yn = (np.arange(H) + 0.5 - H / 2) / K[1, 1]
    floor[yn > 0] = (0.30 / yn[yn > 0])[:, None]
    for depth in (missing, floor):
        o = make_observation(depth, K, cam, NAV2.costmap)
        assert len(o.clear) == 0 and len(o.mark) == 0
    legacy = make_observation(missing, K, cam, nav_config("legacy").costmap)
    assert len(legacy.clear) == W * H // 4  # every strided pixel clears out to 3 m


# ------------------------------------------------------------------ 2D obstacle layer (global costmap)

def test_in_band_point_clears_the_cells_along_its_ray_and_marks_its_end():
    ob = global_layer()
    ob.grid[50, 35] = ob.grid[50, 60] = ob.grid[52, 35] = True  # on the ray, beyond its end, beside it
    ob.update(obs(O, (2.52, 2.52, 0.30)))  # in band, 1.5 m ahead: cell (50, 50)
    assert not ob.grid[50, 20:50].any() and ob.grid[50, 50]
    assert ob.grid[50, 60] and ob.grid[52, 35] and ob.grid.sum() == 3


def test_clearing_ray_is_cut_at_raytrace_max_range():
    ob = global_layer()
    ob.grid[50, 75] = ob.grid[50, 85] = True  # 2.75 m and 3.25 m from the sensor
    ob.update(obs(O, (4.92, 2.52, 0.30)))  # 3.9 m away: clears, marks nothing (beyond 2.5 m)
    assert not ob.grid[50, 75] and ob.grid[50, 85] and ob.grid.sum() == 1


def test_bresenham_is_nav2s_line():
    def loop(start, end):  # Costmap2D / VoxelGrid raytraceLine, written as Nav2's loop
        d = [e - s for s, e in zip(start, end)]
        a = [abs(v) for v in d]
        dom = max(range(len(d)), key=lambda k: (a[k], -k))
        err, pos, out = [a[dom] // 2] * len(d), list(start), []
        for _ in range(a[dom]):
            out.append(tuple(pos))
            pos[dom] += 1 if d[dom] > 0 else -1
            for k in range(len(d)):
                if k != dom:
                    err[k] += a[k]
                    if err[k] >= a[dom]:
                        pos[k] += 1 if d[k] > 0 else -1
                        err[k] -= a[dom]
        return out + [tuple(pos)]

    rng = np.random.default_rng(0)
    for dim in (2, 3):
        start, ends = rng.integers(0, 30, dim), rng.integers(0, 30, (200, dim))
        cells, ray = bresenham(start, ends)
        for u in range(len(ends)):
            assert [tuple(c) for c in cells[ray == u]] == loop(start.tolist(), ends[u].tolist())


# ------------------------------------------------------------------ voxel layer (local costmap)

def test_voxel_ray_frees_its_voxels_and_marks_its_end():
    vox = local_layer()
    for col, lev in ((40, 6), (44, 12)):  # one voxel on the ray, one above it
        vox.marked[30, col, lev], vox.unknown[30, col, lev], vox.costs[30, col] = True, False, LETHAL_OBSTACLE
    vox.update(obs(S, (3.02, 2.52, 0.325)))  # 1 m ahead at the sensor's height: voxel (30, 50, 6)
    assert vox.costs[30, 40] == FREE_SPACE and not vox.marked[30, 30:49, 6].any()
    assert vox.lethal[30, 44]  # another height of the column is not on the ray
    assert vox.lethal[30, 50] and vox.lethal.sum() == 2
    strict = local_layer(unknown_threshold=14)  # 15 unknown voxels left are too many: NO_INFORMATION
    strict.marked[30, 40, 6], strict.costs[30, 40] = True, LETHAL_OBSTACLE
    strict.update(obs(S, (3.02, 2.52, 0.325)))
    assert strict.costs[30, 40] == NO_INFORMATION and not strict.lethal[30, 40]


def test_voxel_column_marks_only_with_enough_occupied_voxels():
    one = local_layer(mark_threshold=1)
    one.update(obs(S, (3.02, 2.52, 0.325)))  # one voxel of column (30, 50)
    assert not one.lethal.any()
    one.update(obs(S, (3.02, 2.52, 0.325), (3.02, 2.52, 0.525)))  # and a second one
    assert one.lethal[30, 50] and one.lethal.sum() == 1
    zero = local_layer(mark_threshold=0)
    zero.update(obs(S, (3.02, 2.52, 0.325)))
    assert zero.lethal[30, 50] and zero.lethal.sum() == 1
    high = local_layer()  # above the 16 x 5 cm grid: clears up to its top, marks nothing
    high.update(obs(S, (3.02, 2.52, 1.2)))
    assert not high.lethal.any()


# ------------------------------------------------------------------ footprint clearing

def test_footprint_is_cleared():
    pose, r = (2.01, 2.5, 0.0), NAV2.robot  # footprint x 1.66 .. 2.36, y 2.345 .. 2.655
    inside, outside = (2.2, 2.52, 0.2), (2.6, 2.52, 0.2)
    ob = global_layer()
    ob.update(obs(O, inside, outside))
    vox = local_layer()
    vox.update(obs(S, inside, outside))
    assert ob.grid[50, 44] and vox.lethal[30, 34]
    ob.clear_footprint(pose, r.footprint_length, r.footprint_width)
    vox.clear_footprint(pose, r.footprint_length, r.footprint_width)
    assert not ob.grid[50, 44] and ob.grid[50, 52] and not vox.lethal[30, 34] and vox.lethal[30, 42]
    rows, cols = footprint_cells(pose, r.footprint_length, r.footprint_width, (0.0, 0.0), 0.05, (100, 100))
    assert (rows.min(), rows.max(), cols.min(), cols.max()) == (46, 53, 33, 47)
    legacy = ObstacleLayer(replace(NAV2.costmap, rolling_window_size=6.0), (0.0, 0.0))
    legacy.recentre(2.0, 2.5)
    legacy.grid[:] = True
    legacy.clear_footprint(pose, r.footprint_length, r.footprint_width)
    assert (~legacy.grid).sum() == len(rows)


@pytest.mark.parametrize("enabled", [True, False])
def test_costmaps_clear_the_footprint_every_update(enabled):
    cfg = replace(NAV2, costmap=replace(NAV2.costmap, footprint_clearing_enabled=enabled))
    cm = Nav2Costmaps(cfg, GridMap(np.zeros((100, 200), bool), (0.0, 0.0), 0.05))
    cm.update((2.0, 2.5, 0.0), t=0.0)
    cm.obstacles.grid[50, 40] = True
    cm.voxels.costs[30, 30] = LETHAL_OBSTACLE
    cm.update((2.0, 2.5, 0.0), t=1.0)
    assert cm.obstacles.grid[50, 40] == (not enabled) and cm.voxels.lethal[30, 30] == (not enabled)


# ------------------------------------------------------------------ the two costmaps

def one_return_frame(cam_x: float, dist: float):
    """(depth, T) of a level camera at (cam_x, 2.5, 0.3) with one return `dist` ahead."""
    depth = np.zeros((H, W), np.float32)
    depth[H // 2 - 5, W // 2] = dist  # a pixel the stride-2 sampling keeps
    return depth, level_camera(cam_x, 2.5)


def test_global_costmap_keeps_a_mark_the_local_window_scrolled_past():
    cm = Nav2Costmaps(NAV2, GridMap(np.zeros((100, 200), bool), (0.0, 0.0), 0.05))
    depth, T = one_return_frame(1.8, 0.7)
    point = make_observation(depth, K, T, NAV2.costmap).mark[0]
    cm.update((1.5, 2.5, 0.0), depth, K, T, t=0.0)
    assert cm.grid.cost_at(point[0], point[1]) == LETHAL_OBSTACLE
    assert cm.controller_grid.cost_at(point[0], point[1]) == LETHAL_OBSTACLE
    for k in range(1, 13):  # drive 5 m on without frames
        cm.update((1.5 + 5.0 * k / 12, 2.5, 0.0), t=0.1 * k)
    x0, y0, x1, y1 = cm.window_bounds()
    assert not x0 <= point[0] < x1 and not cm.voxels.lethal.any()
    assert cm.grid.cost_at(point[0], point[1]) == LETHAL_OBSTACLE
    cm.clear_global()
    assert cm.grid.cost_at(point[0], point[1]) == FREE_SPACE


def test_global_costmap_updates_at_its_frequency_local_at_its_own():
    cm = Nav2Costmaps(NAV2, GridMap(np.zeros((100, 200), bool), (0.0, 0.0), 0.05))
    cm.update((1.5, 2.5, 0.0), np.zeros((H, W), np.float32), K, level_camera(1.8, 2.5), t=0.0)
    depth, T = one_return_frame(1.8, 0.7)
    point = make_observation(depth, K, T, NAV2.costmap).mark[0]
    cm.update((1.5, 2.5, 0.0), depth, K, T, t=0.2)  # local (5 Hz) takes it, global (1 Hz) not yet
    assert cm.controller_grid.cost_at(*point[:2]) == LETHAL_OBSTACLE and cm.grid.cost_at(*point[:2]) == FREE_SPACE
    cm.update((1.5, 2.5, 0.0), t=0.6)
    assert cm.grid.cost_at(*point[:2]) == FREE_SPACE
    cm.update((1.5, 2.5, 0.0), t=1.0)  # the global costmap's next update uses the latest frame
    assert cm.grid.cost_at(*point[:2]) == LETHAL_OBSTACLE


# ------------------------------------------------------------------ closed loop, controllers, determinism

def closed_loop(cfg: NavConfig, seed: int, steps: int, world: World2D | None = None):
    world = world or wall_world(glass=False)
    nav = Navigator(cfg, world.static_map(), GOAL, seed=seed)
    x, y, yaw = START
    out = []
    for k in range(steps):
        depth, T = world.camera((x, y, yaw))
        cmd = nav.step(k * 0.1, (x, y, yaw), depth, K, T)
        out.append((cmd, (x, y, yaw)))
        x, y, yaw = x + cmd.vx * math.cos(yaw) * 0.1, y + cmd.vx * math.sin(yaw) * 0.1, yaw + cmd.wz * 0.1
    return out


@pytest.mark.parametrize("controller", ["rpp", "mppi"])
def test_same_seed_same_trial_bit_for_bit(controller):
    cfg = replace(NAV2, local_controller=controller)
    a = closed_loop(cfg, seed=3, steps=40)
    assert a == closed_loop(cfg, seed=3, steps=40)
    assert max(c.vx for c, _ in a) > 0.2  # it drives
    if controller == "mppi":
        assert closed_loop(cfg, seed=4, steps=40) != a  # the seed drives the sampling


@pytest.mark.parametrize("controller", ["rpp", "mppi"])
def test_nav2_profile_reaches_the_goal_and_still_meets_invisible_glass(controller):
    cfg = replace(NAV2, local_controller=controller)
    outcome, cmds, nav = run(wall_world(glass=False), START, GOAL, cfg=cfg)
    assert outcome == "success", nav.events
    assert max(abs(c.vx) for c in cmds) <= 0.5 + 1e-12 and max(abs(c.wz) for c in cmds) <= 1.0 + 1e-12
    outcome, _, nav = run(wall_world(glass=True), START, GOAL, cfg=cfg)
    assert outcome == "collision" and nav.hit_glass, (outcome, nav.events)


@pytest.mark.slow  # ~130 MPPI steps (10-40 s); not an acceptance check
def test_mppi_swerves_around_an_obstacle_on_the_path_where_pure_pursuit_stops():
    occ = np.zeros((80, 120), bool)  # local costmap 6 x 4 m from (-1, -2)
    occ[38:42, 38:42] = True  # a 0.2 m block on the path at x = 0.9 .. 1.1
    grid = CostGrid(inflate(occ, 0.05, NAV2.robot.inscribed_radius, 0.70, 3.0), (-1.0, -2.0), 0.05)
    path = np.stack([np.arange(0.0, 4.0, 0.05), np.zeros(80)], axis=1)
    cfg = replace(NAV2, local_controller="mppi")
    rpp = RegulatedPurePursuit(cfg)
    assert rpp.compute(Pose2D(0.2, 0.0, 0.0), path, grid, Command(0.5, 0.0)).collision
    mppi, checker = MPPIController(cfg, seed=0), RegulatedPurePursuit(cfg)
    x, y, yaw, cmd = 0.0, 0.0, 0.0, Command(0.0, 0.0)
    for _ in range(200):  # it slows, turns away, passes beside the block and rejoins the path
        res = mppi.compute(Pose2D(x, y, yaw), path, grid, cmd, period=0.1)
        assert not res.collision
        cmd = res.cmd
        x, y, yaw = x + cmd.vx * math.cos(yaw) * 0.1, y + cmd.vx * math.sin(yaw) * 0.1, yaw + cmd.wz * 0.1
        assert not checker.in_collision(grid, np.array([[x, y, yaw]]))
        if x > 1.8:
            break
    assert x > 1.8 and abs(y) < 1.0


def test_mppi_reports_no_valid_control_when_boxed_in():
    grid = CostGrid(np.full((40, 40), LETHAL_OBSTACLE, np.uint8), (-1.0, -1.0), 0.05)
    res = MPPIController(NAV2, seed=0).compute(Pose2D(0.0, 0.0, 0.0), np.array([[0.0, 0.0], [1.0, 0.0]]), grid,
                                               Command(0.0, 0.0), period=0.1)
    assert res.collision and res.cmd == Command(0.0, 0.0)


# ------------------------------------------------------------------ the profile's values

def test_nav2_profile_follows_nav2_defaults():
    c, loc, p, ctl, rec = NAV2.costmap, NAV2.local_costmap, NAV2.planner, NAV2.controller, NAV2.recovery
    assert (c.clear_missing_returns, c.clear_out_of_band, c.footprint_clearing_enabled) == (False, False, True)
    assert (c.update_frequency, c.resolution, c.max_obstacle_height, c.obstacle_max_range, c.raytrace_max_range) == \
        (1.0, 0.05, 2.0, 2.5, 3.0)
    assert (loc.enabled, loc.rolling_window_size, loc.update_frequency) == (True, 3.0, 5.0)
    assert (loc.origin_z, loc.z_resolution, loc.z_voxels, loc.mark_threshold, loc.unknown_threshold) == \
        (0.0, 0.05, 16, 0, 15)
    assert (p.replan_frequency, p.replan_when_blocked) == (1.0, False)
    assert p.cost_travel_multiplier == pytest.approx(0.8 * 252 / 50)
    assert (ctl.use_velocity_scaled_lookahead_dist, ctl.lookahead_dist) == (False, 0.6)
    assert (rec.backup_dist, rec.backup_speed, rec.spin_dist, rec.wait_duration, rec.number_of_retries) == \
        (0.30, 0.05, 1.57, 5.0, 6)
    m = MPPIConfig()
    assert (m.batch_size, m.time_steps, m.model_dt, m.vx_std, m.wz_std, m.temperature, m.gamma) == \
        (1000, 56, 0.05, 0.2, 0.4, 0.3, 0.015)
    assert nav_config("legacy") == NavConfig() and NavConfig().local_controller == "rpp"
    assert DEFAULT_NAV_PROFILE == "nav2" and nav_config() == NAV2
    assert set(CONTROLLERS) == set(LOCAL_CONTROLLERS)  # every valid name has a controller


@pytest.mark.parametrize("overrides,match", [
    ({"local_controller": "dwb"}, r"local_controller: 'dwb' is unknown; expected one of \['mppi', 'rpp'\]"),
    ({"local_controller": 1.0}, "must be a name"),
    ({"footprint_clearing_enabled": 1.0}, "must be true or false"),
    ({"replan_frequency": True}, "must be a number"),
    ({"z_voxels": 17.0}, "LocalCostmapConfig.z_voxels"),
    ({"update_frequency": 2.0}, "ambiguous"),
    ({"mppi.batch_size": 0.0}, "MPPIConfig.batch_size"),
])
def test_nav_config_rejects_bad_overrides(overrides, match):
    with pytest.raises(ValueError, match=match):
        nav_config("nav2", overrides)


def test_overrides_and_layout_checks():
    cfg = nav_config("nav2", {"local_controller": "mppi", "costmap.min_obstacle_height": 0.1, "z_voxels": 10.0})
    assert cfg.local_controller == "mppi" and cfg.costmap.min_obstacle_height == 0.1
    assert cfg.local_costmap.z_voxels == 10
    with pytest.raises(ValueError, match="CostmapConfig.update_frequency"):
        NavConfig(costmap=CostmapConfig(update_frequency=1.0))  # the legacy layout updates on every frame


def test_bench_nav_prints_a_row_per_profile_and_controller(capsys):
    from experiments.cli import main

    assert main(["bench", "nav", "--repeats", "1", "--profiles", "nav2", "--controllers", "rpp,mppi"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines() if line.startswith("nav2")]
    assert [r[1] for r in rows] == ["rpp", "mppi"] and all(float(v) > 0 for r in rows for v in r[2:])
    assert main(["bench", "nav", "--profiles", "nav3"]) == 2
