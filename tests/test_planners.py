"""Unit tests of planners/: config, inflation law, planner optimality, obstacle layer
marking/clearing, controller regulation, recoveries, depth sources, import hygiene."""

from __future__ import annotations

import heapq
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from planners import (CostmapConfig, GridMap, NavConfig, Obs, RobotConfig, make_depth_source)
from planners.depth_sources import DepthSourceError
from planners.controller import RegulatedPurePursuit
from planners.costmap import CostGrid, LayeredCostmap, inflation_cost
from planners.global_planner import plan, traversal_weights
from planners.obstacle_layer import ObstacleLayer
from planners.recovery import BackUp, Spin, Wait
from planners.types import Command, Pose2D

W, H = 160, 90
K = np.array([[W / 2 / math.tan(math.radians(43.5)), 0, W / 2],
              [0, H / 2 / math.tan(math.radians(29.0)), H / 2], [0, 0, 1.0]])


def level_camera(x=0.0, y=0.0, z=0.35, yaw=0.0) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = np.array([[s, 0, c], [-c, 0, s], [0, -1, 0]], float)
    T[:3, 3] = (x, y, z)
    return T


# ------------------------------------------------------------------ config

def test_config_defaults_and_derived_radii():
    cfg = NavConfig()
    assert cfg.robot.inscribed_radius == pytest.approx(0.155)
    assert cfg.robot.circumscribed_radius == pytest.approx(0.3828, abs=1e-4)
    assert cfg.costmap.obstacle_max_range == 2.5 and cfg.costmap.raytrace_max_range == 3.0
    assert cfg.controller.rotate_to_heading_min_angle == 0.785 and cfg.xy_goal_tolerance == 0.25
    assert cfg.recovery.number_of_retries == 6 and cfg.to_dict()["recovery"]["backup_speed"] == 0.15


@pytest.mark.parametrize("make,field", [
    (lambda: CostmapConfig(resolution=0.0), "CostmapConfig.resolution"),
    (lambda: CostmapConfig(max_obstacle_height=0.0), "CostmapConfig.max_obstacle_height"),
    (lambda: RobotConfig(max_linear_vel=-1.0), "RobotConfig.max_linear_vel"),
    (lambda: NavConfig(xy_goal_tolerance=0.0), "NavConfig.xy_goal_tolerance"),
    (lambda: CostmapConfig(pixel_stride=2.5), "CostmapConfig.pixel_stride"),
])
def test_config_rejects_bad_values(make, field):
    with pytest.raises(ValueError, match=field):
        make()


# ------------------------------------------------------------------ inflation

def test_inflation_matches_nav2_formula_exactly():
    cfg = NavConfig()
    occ = np.zeros((31, 37), bool)
    occ[10, 12] = occ[20, 25] = occ[5:8, 30] = True
    grid = LayeredCostmap(cfg, GridMap(occ, (1.0, -2.0), 0.05)).grid.costs
    obst = np.argwhere(occ)
    r_ins, k, res = cfg.robot.inscribed_radius, cfg.costmap.cost_scaling_factor, 0.05
    for (i, j), got in np.ndenumerate(grid):
        d = min(math.hypot(i - a, j - b) for a, b in obst)  # cells, brute force
        if d == 0:
            want = 254
        elif d * res <= r_ins:
            want = 253
        elif d <= math.ceil(cfg.costmap.inflation_radius / res - 1e-9):
            want = int(252 * math.exp(-k * (d * res - r_ins)))
        else:
            want = 0
        assert got == want, (i, j, d)
    assert inflation_cost(np.array([0.0]), res, r_ins, 0.7, k)[0] == 254


# ------------------------------------------------------------------ planner

def brute_dijkstra(w: np.ndarray, start, goal) -> float:
    """Reference: 8-connected Dijkstra with edge cost (w_a + w_b) / 2 * step length."""
    dist = {start: 0.0}
    heap = [(0.0, start)]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if (r, c) == goal:
            return d
        if d > dist[(r, c)]:
            continue
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if (dr or dc) and 0 <= rr < w.shape[0] and 0 <= cc < w.shape[1] and np.isfinite(w[rr, cc]):
                    nd = d + (w[r, c] + w[rr, cc]) / 2 * math.hypot(dr, dc)
                    if nd < dist.get((rr, cc), math.inf):
                        dist[(rr, cc)] = nd
                        heapq.heappush(heap, (nd, (rr, cc)))
    return math.inf


@pytest.mark.parametrize("seed", range(6))
def test_planner_is_optimal_on_small_grids(seed):
    rng = np.random.default_rng(seed)
    costs = rng.integers(0, 253, size=(14, 17)).astype(np.uint8)
    costs[rng.random(costs.shape) < 0.2] = 254
    costs[rng.random(costs.shape) < 0.05] = 253
    costs[1, 1] = costs[12, 15] = 0
    grid = CostGrid(costs, (0.0, 0.0), 0.1)
    start, goal = (0.15, 0.15), (1.55, 1.25)
    res = plan(grid, start, goal, cost_travel_multiplier=3.0)
    w = traversal_weights(costs, 3.0)
    ref = brute_dijkstra(w, (1, 1), (12, 15))
    if math.isinf(ref):
        assert res.path is None
        return
    assert res.cost == pytest.approx(ref, rel=1e-9)
    cells = res.cells
    assert tuple(cells[0]) == (1, 1) and tuple(cells[-1]) == (12, 15)
    steps = np.abs(np.diff(cells, axis=0))
    assert steps.max() == 1 and np.all(np.isfinite(w[cells[:, 0], cells[:, 1]]))
    walked = sum((w[tuple(a)] + w[tuple(b)]) / 2 * math.hypot(*(b - a)) for a, b in zip(cells[:-1], cells[1:]))
    assert walked == pytest.approx(ref, rel=1e-9)


def test_planner_fails_cleanly_when_goal_occupied_or_unreachable():
    costs = np.zeros((10, 10), np.uint8)
    costs[:, 5] = 254
    grid = CostGrid(costs, (0.0, 0.0), 0.1)
    assert plan(grid, (0.15, 0.15), (0.85, 0.15)).reason == "no path between start and goal"
    assert "occupied" in plan(grid, (0.15, 0.15), (0.55, 0.15)).reason
    assert "outside" in plan(grid, (0.15, 0.15), (5.0, 0.15)).reason


# ------------------------------------------------------------------ obstacle layer

def wall_depth(dist: float, z: float = 0.35) -> np.ndarray:
    """Depth of a level camera facing a wall at planar distance `dist`, floor below."""
    yn = (np.arange(H) + 0.5 - H / 2) / K[1, 1]
    floor = np.where(yn > 0, z / np.maximum(yn, 1e-9), np.inf)
    return np.minimum(np.full((H, W), dist), floor[:, None]).astype(np.float32)


def layer(**kw) -> ObstacleLayer:
    ob = ObstacleLayer(CostmapConfig(**kw), (-5.0, -5.0))
    ob.recentre(0.0, 0.0)
    return ob


def cell(ob: ObstacleLayer, x: float, y: float) -> tuple[int, int]:
    return int((y - ob.origin[1]) // ob.res), int((x - ob.origin[0]) // ob.res)


@pytest.mark.parametrize("kind", ["return_behind", "missing_return"])
def test_clearing_removes_phantom_obstacle(kind):
    ob = layer(pixel_stride=2)
    phantom = cell(ob, -0.48, 0.02)  # 1 m in front of the camera at x = -1.5
    ob.grid[phantom] = True
    far = cell(ob, 1.72, 0.02)  # beyond raytrace_max_range (3.0 m horizontal from the camera)
    ob.grid[far] = True
    depth = wall_depth(2.32) if kind == "return_behind" else np.zeros((H, W), np.float32)
    ob.update(depth, K, level_camera(x=-1.5))
    assert not ob.grid[phantom]
    assert ob.grid[far]
    if kind == "return_behind":
        assert ob.grid[cell(ob, 0.82, 0.02)]  # the wall itself (x = 0.82) is marked


def test_missing_returns_do_not_clear_when_disabled():
    ob = layer(clear_missing_returns=False)
    phantom = cell(ob, -0.48, 0.02)
    ob.grid[phantom] = True
    ob.update(np.zeros((H, W), np.float32), K, level_camera(x=-1.5))
    assert ob.grid[phantom]


@pytest.mark.parametrize("height,max_h,marked", [(0.02, 2.0, False), (0.3, 2.0, True), (1.2, 2.0, True),
                                                 (1.2, 1.0, False)])
def test_height_band_filters_points(height, max_h, marked):
    x_t = 2.0  # planar depth of the single return; its pixel row sets the height
    row = int(np.floor(K[1, 2] - (height - 0.35) / x_t * K[1, 1]))
    z_pix = 0.35 - (row + 0.5 - K[1, 2]) / K[1, 1] * x_t
    assert abs(z_pix - height) < 0.03
    depth = np.zeros((H, W), np.float32)
    depth[row, W // 2] = x_t
    ob = layer(min_obstacle_height=0.05, max_obstacle_height=max_h, pixel_stride=1)
    ob.update(depth, K, level_camera())
    assert bool(ob.grid.any()) == marked


def test_rolling_window_keeps_then_forgets():
    ob = layer()
    ob.grid[cell(ob, 1.0, 1.0)] = True
    ob.recentre(0.5, 0.0)
    assert ob.grid[cell(ob, 1.0, 1.0)]
    ob.recentre(10.0, 0.0)
    assert not ob.grid.any()


# ------------------------------------------------------------------ controller

def straight_path(y=0.0) -> np.ndarray:
    x = np.arange(0.0, 5.0, 0.05)
    return np.stack([x, np.full_like(x, y)], axis=1)


def grid_with(occ_rows: slice | None = None) -> CostGrid:
    occ = np.zeros((100, 140), bool)
    if occ_rows is not None:
        occ[occ_rows, :] = True
    return LayeredCostmap(NavConfig(), GridMap(occ, (-1.0, -2.5), 0.05)).grid


def test_controller_slows_near_obstacles():
    rpp = RegulatedPurePursuit(NavConfig())
    free = rpp.compute(Pose2D(0.0, 0.0, 0.0), straight_path(), grid_with(), Command(0.5, 0.0))
    near_grid = grid_with(slice(56, 58))  # a wall ~0.3 m to the left (y in [0.3, 0.4))
    near = rpp.compute(Pose2D(0.0, 0.0, 0.0), straight_path(), near_grid, Command(0.5, 0.0))
    assert free.cmd.vx == pytest.approx(0.5) and not free.collision
    assert 0.25 <= near.cmd.vx < 0.45 and not near.collision
    assert near.cmd.wz == pytest.approx(0.0, abs=1e-9)


def test_controller_rotates_in_place_for_large_heading_error():
    rpp = RegulatedPurePursuit(NavConfig())
    res = rpp.compute(Pose2D(0.0, 0.0, math.pi / 2 + 0.1), straight_path(), grid_with(), Command(0.0, 0.0))
    assert res.rotating and res.cmd.vx == 0.0 and res.cmd.wz == pytest.approx(-1.0)
    small = rpp.compute(Pose2D(0.0, 0.0, 0.5), straight_path(), grid_with(), Command(0.0, 0.0))
    assert not small.rotating and small.cmd.vx > 0 and small.cmd.wz < 0


def test_controller_detects_collision_ahead():
    occ = np.zeros((100, 140), bool)
    occ[:, 30:32] = True  # a wall across the path at x = 0.5 m
    grid = CostGrid(np.where(occ, 254, 0).astype(np.uint8), (-1.0, -2.5), 0.05)
    rpp = RegulatedPurePursuit(NavConfig())
    assert rpp.compute(Pose2D(-0.3, 0.0, 0.0), straight_path(), grid, Command(0.5, 0.0)).collision
    assert not rpp.compute(Pose2D(-0.3, 0.0, 0.0), straight_path(), grid_with(), Command(0.5, 0.0)).collision


# ------------------------------------------------------------------ recovery

def drive(behaviour, pose=(0.0, 0.0, 0.0), dt=0.05, t_max=20.0):
    grid = grid_with()
    x, y, yaw = pose
    behaviour.start(0.0, Pose2D(x, y, yaw))
    t = 0.0
    while t < t_max:
        cmd, state = behaviour.step(t, Pose2D(x, y, yaw), grid)
        if state != "running":
            return state, (x, y, yaw), t
        x, y, yaw = x + cmd.vx * math.cos(yaw) * dt, y + cmd.vx * math.sin(yaw) * dt, yaw + cmd.wz * dt
        t += dt
    return "timeout", (x, y, yaw), t


def test_recovery_behaviours():
    cfg = NavConfig()
    rpp = RegulatedPurePursuit(cfg)
    state, (_, _, yaw), _ = drive(Spin(cfg, rpp, lambda: None))
    assert state == "succeeded" and 1.57 <= yaw < 1.57 + 0.06
    state, (x, y, _), _ = drive(BackUp(cfg, rpp, lambda: None))
    assert state == "succeeded" and -0.31 < x <= -0.30 and y == 0.0
    state, _, t = drive(Wait(cfg, rpp, lambda: None))
    assert state == "succeeded" and t == pytest.approx(5.0, abs=0.051)


# ------------------------------------------------------------------ depth sources

def obs(sensor=None, gt=None) -> Obs:
    return Obs(np.zeros((H, W, 3), np.uint8), sensor, gt, K)


def test_sensor_and_oracle_sources():
    sensor = wall_depth(2.0)
    sensor[:5] = 0.0
    assert np.array_equal(make_depth_source("sensor")(obs(sensor=sensor)), sensor)
    gt = wall_depth(2.0)
    gt[:5] = np.inf
    out = make_depth_source("oracle")(obs(gt=gt))
    assert out.dtype == np.float32 and np.all(out[:5] == 0) and np.array_equal(out[5:], gt[5:])
    with pytest.raises(ValueError, match="gt_depth is None"):
        make_depth_source("oracle")(obs(sensor=sensor))
    scaled = make_depth_source("oracle:scale=0.85")(obs(gt=gt))  # a model whose metric scale is 15% short
    assert scaled.dtype == np.float32 and np.all(scaled[:5] == 0)
    assert np.allclose(scaled[5:], 0.85 * gt[5:])


@pytest.fixture
def custom_module(tmp_path, monkeypatch):
    (tmp_path / "fake_depth_models.py").write_text(textwrap.dedent("""
        import numpy as np
        GT = None
        def metric(rgb, K):
            return np.full(rgb.shape[:2], 1.5, np.float32)
        def affine(rgb, K):
            return {"depth": ((GT - 0.5) / 2.0).astype(np.float32), "output": "affine"}
        def wrong_dtype(rgb, K):
            return np.ones(rgb.shape[:2], np.float64)
        def wrong_shape(rgb, K):
            return np.ones((3, 3), np.float32)
        def nan(rgb, K):
            return np.full(rgb.shape[:2], np.nan, np.float32)
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    import fake_depth_models
    yield fake_depth_models
    sys.modules.pop("fake_depth_models", None)


def test_custom_callable_metric_and_affine(custom_module):
    src = make_depth_source("custom:fake_depth_models:metric")
    assert src.name == "custom" and np.all(src(obs()) == 1.5) and src.output == "metric"
    gt = wall_depth(2.0)
    custom_module.GT = gt
    sensor = gt.copy()
    sensor[:, :20] = 7.5  # glass leaking the background: outliers the trimmed fit drops
    aligned = make_depth_source("custom:fake_depth_models:affine", tau=0.2)
    out = aligned(obs(sensor=sensor))
    assert aligned.output == "affine" and np.allclose(out, gt, rtol=1e-4)
    a_b = aligned.scale_shift
    out2 = aligned(obs(sensor=np.zeros_like(sensor)))  # no valid sensor pixels: reuse the last fit
    assert aligned.scale_shift == a_b and np.allclose(out2, gt, rtol=1e-4)


@pytest.mark.parametrize("spec,match", [
    ("lidar", "unknown; valid"),
    ("student:/nonexistent/model.onnx", "does not exist"),
    ("custom:/nonexistent/m.onnx", "does not exist"),
    ("custom:no_such_module_xyz:fn", "cannot import"),
    ("custom:fake_depth_models:missing", "no callable"),
    ("sensor:extra", "takes no argument"),
    ("oracle:0.9", "oracle:scale=S"),
    ("oracle:scale=x", "oracle:scale=S"),
    ("oracle:scale=20", "in \\[0.1, 10\\]"),
])
def test_make_depth_source_errors(spec, match, custom_module):
    with pytest.raises(ValueError, match=match):
        make_depth_source(spec)


@pytest.mark.parametrize("fn,match", [("wrong_dtype", "expected float32"), ("wrong_shape", "does not match"),
                                      ("nan", r"only 0.0% of the metric output is valid \(NaN 100.0%")])
def test_custom_callable_contract_violations(fn, match, custom_module):
    with pytest.raises(ValueError, match=match):
        make_depth_source(f"custom:fake_depth_models:{fn}")(obs())


# ------------------------------------------------------------------ hygiene

def test_planners_imports_no_sim_stack():
    root = Path(__file__).resolve().parents[1]
    code = ("import sys, planners, planners.depth_sources, planners.navigator, planners.costmap, planners.global_planner; "
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('mujoco', 'sim', 'worlds', 'torch') "
            "and m not in ('worlds', 'worlds.pose')); "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    for f in (root / "planners").glob("*.py"):
        text = f.read_text().replace("from worlds.pose import", "")  # the one pose type, import-free
        for mod in ("mujoco", "sim", "worlds"):
            assert f"import {mod}" not in text and f"from {mod}" not in text, f.name


def test_student_onnx_source_aligns_to_sensor(tmp_path, ramp_onnx):
    from optigeo.runtime import OnnxDepthModel

    path = ramp_onnx(tmp_path / "ramp.onnx", "affine")
    rgb = np.full((H, W, 3), 128, np.uint8)
    pred = OnnxDepthModel(path).infer(rgb, K).depth.astype(np.float64)
    sensor = (2.0 * pred + 0.5).astype(np.float32)
    sensor[:, :15] = 9.0  # leaking glass: outliers for the trimmed fit
    src = make_depth_source(f"student:{path}", tau=0.2)
    out = src(Obs(rgb, sensor, None, K))
    assert src.output == "affine" and out.shape == (H, W) and out.dtype == np.float32
    seen = np.isfinite(pred)  # the model's crop of the frame (its aspect, not the frame's)
    assert 0.8 < seen.mean() < 1.0
    assert np.allclose(out[:, 15:][seen[:, 15:]], sensor[:, 15:][seen[:, 15:]], rtol=1e-3)
    assert np.all(out[~seen] == 0)  # no prediction there: unknown, never the sensor's depth


def test_student_onnx_metric_model_is_used_as_is(tmp_path, ramp_onnx):
    from optigeo.runtime import OnnxDepthModel

    path = ramp_onnx(tmp_path / "ramp_metric.onnx", "metric")
    rgb = np.full((H, W, 3), 128, np.uint8)
    pred = OnnxDepthModel(path).infer(rgb, K).depth
    sensor = np.full((H, W), 7.0, np.float32)  # a sensor that disagrees everywhere: not used
    src = make_depth_source(f"student:{path}")
    out = src(Obs(rgb, sensor, None, K))
    assert src.output == "metric" and src.scale_shift is None
    np.testing.assert_array_equal(out, np.where(np.isfinite(pred), pred, 0))  # outside the model's crop: unknown
    assert out.max() < 3.0  # the model's metres, not pulled towards the sensor's 7 m


@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")  # the broken model's shift
def test_student_onnx_mask_off_everywhere_is_unknown_but_broken_numbers_are_an_error(tmp_path, ramp_onnx):
    """A model whose mask says "no surface" on the whole frame (a textureless wall filling the
    view) gives an unknown frame; a model whose numbers are unusable (depth <= 0) is refused."""
    rgb = np.full((H, W, 3), 128, np.uint8)
    blind = ramp_onnx(tmp_path / "blind.onnx", "metric", mask_logit=-9.0)
    src = make_depth_source(f"student:{blind}")
    assert np.all(src(Obs(rgb, None, None, K)) == 0)
    broken = ramp_onnx(tmp_path / "broken.onnx", "metric", points_scale=-1.0)
    with pytest.raises(DepthSourceError, match=rf"student:{broken}: only 0.0% of the metric output is valid"):
        make_depth_source(f"student:{broken}")(Obs(rgb, None, None, K))


def test_sources_say_whether_they_read_the_sensor(tmp_path, ramp_onnx, custom_module):
    """Only a source that never reads obs.sensor_depth lets the loop skip the sensor model."""
    metric = ramp_onnx(tmp_path / "ramp_metric.onnx", "metric")
    affine = ramp_onnx(tmp_path / "ramp.onnx", "affine")
    reads = {spec: make_depth_source(spec).reads_sensor for spec in (
        "sensor", "oracle", f"student:{metric}", f"student-aligned:{metric}", f"student:{affine}",
        "custom:fake_depth_models:metric")}
    assert reads == {"sensor": True, "oracle": False, f"student:{metric}": False,
                     f"student-aligned:{metric}": True, f"student:{affine}": True,
                     "custom:fake_depth_models:metric": True}  # a callable may read it: assumed to


def test_student_aligned_fits_even_a_metric_model_to_the_sensor(tmp_path, ramp_onnx):
    """student-aligned:M.onnx: the sensor-anchored trimmed scale-shift of an affine student,
    applied to a metric one (the study's `student-aligned` row)."""
    from optigeo.runtime import OnnxDepthModel

    path = ramp_onnx(tmp_path / "ramp_metric.onnx", "metric")
    rgb = np.full((H, W, 3), 128, np.uint8)
    pred = OnnxDepthModel(path).infer(rgb, K).depth.astype(np.float64)
    sensor = (2.0 * pred + 0.5).astype(np.float32)  # the same scene in other units
    src = make_depth_source(f"student-aligned:{path}")
    out = src(Obs(rgb, sensor, None, K))
    assert src.output == "metric" and src.scale_shift is not None
    seen = np.isfinite(pred)
    np.testing.assert_allclose(out[seen], sensor[seen], rtol=1e-4)
    assert np.all(out[~seen] == 0)
    with pytest.raises(ValueError, match="student runs as ONNX"):
        make_depth_source("student-aligned:model.pt")
