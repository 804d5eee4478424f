"""Depth-sensor models on hand-built frames with known geometry, and on rendered
worlds: the navigation acceptance on the study scenes and the D435 calibration
against real ClearGrasp frames on the tabletop generator."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from sim.sensors import (DROPOUT, LEAK, MIRROR_VIRTUAL, PRESETS, SURFACE, DepthSensor, SensorConfig,
                         sensor_config)
from sim.camera import intrinsics
from sim.frame import Frame
from sim.sensors.fields import (depth_edges, fresnel_reflectance, glass_edge_distance, incidence_cos, normal_cdf,
                                normal_f32, smooth_normal)
from sim.sensors.synthetic import make_frame, plane_frame, region_frame, tabletop_glass_frame
from worlds.optics import CLASS_INDEX

PHYSICAL = [p for p, c in PRESETS.items() if c.kind != "ideal"]


def _measure(preset: str, frame, seed: int = 0, **overrides):
    return DepthSensor(sensor_config(preset, **overrides)).measure_with_kind(frame, np.random.default_rng(seed))


@pytest.mark.parametrize("frame", [plane_frame(1.5), region_frame(3.0, 1.0, "transparent"),
                                   region_frame(2.0, 1.5, "mirror", z_mirror=4.0),
                                   tabletop_glass_frame(np.random.default_rng(3))])
def test_ideal_is_ground_truth(frame):
    depth, kind = _measure("ideal", frame)
    expected = np.where(np.isfinite(frame.depth), frame.depth, 0.0).astype(np.float32)
    assert depth.dtype == np.float32 and np.array_equal(depth, expected)
    assert np.array_equal(kind > 0, np.isfinite(frame.depth))


@pytest.mark.parametrize("preset", list(PRESETS))
def test_deterministic_and_seed_dependent(preset):
    frame = tabletop_glass_frame(np.random.default_rng(1))
    a, ka = _measure(preset, frame, seed=7)
    b, kb = _measure(preset, frame, seed=7)
    assert a.tobytes() == b.tobytes() and ka.tobytes() == kb.tobytes()
    if preset != "ideal":
        assert a.tobytes() != _measure(preset, frame, seed=8)[0].tobytes()


@pytest.mark.parametrize("preset", list(PRESETS))
def test_output_is_finite_zero_for_no_return(preset):
    frame = tabletop_glass_frame(np.random.default_rng(2))
    depth, kind = _measure(preset, frame)
    assert depth.dtype == np.float32 and depth.shape == frame.depth.shape
    assert np.isfinite(depth).all() and (depth >= 0).all()
    assert np.array_equal(depth == 0, kind == DROPOUT)


@pytest.mark.parametrize("field,value,needle", [
    ("subpixel_std", -0.1, "subpixel_std=-0.1"), ("flying_prob", 1.5, "flying_prob=1.5"),
    ("glass_leak_prob", -0.01, "glass_leak_prob"), ("min_range", 3.0, "min_range=3.0"),
    ("tof_noise_a", float("nan"), "tof_noise_a"), ("kind", "lidar", "kind='lidar'"),
])
def test_bad_parameters_raise(field, value, needle):
    with pytest.raises(ValueError, match=needle.replace("(", r"\(")):
        sensor_config("d435", **{field: value, "max_range": 2.0} if field == "min_range" else {field: value})


def test_validation_message_gives_allowed_range():
    with pytest.raises(ValueError, match=r"allowed range \[0.0, 1.0\]"):
        SensorConfig(opaque_dropout_prob=2.0)


def test_unknown_preset_and_field():
    with pytest.raises(ValueError, match="d435.*ideal|ideal.*d435"):
        sensor_config("kinect")
    with pytest.raises(ValueError, match="baselin"):
        sensor_config("d435", baselin=0.1)


def test_config_is_frozen_and_serialisable():
    cfg = sensor_config("tof")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.min_range = 1.0  # type: ignore[misc]
    d = json.loads(json.dumps(cfg.to_dict()))
    assert d["preset"] == "tof" and set(d) == set(SensorConfig.field_names())
    assert json.loads(json.dumps(PRESETS["ideal"].to_dict()))["max_range"] == "inf"


@pytest.mark.parametrize("preset", ["d435", "d455"])
@pytest.mark.parametrize("z", [1.0, 2.0, 3.0])
def test_stereo_noise_follows_z_squared(preset, z):
    cfg = sensor_config(preset, disparity_step=0.0, depth_unit=0.0, opaque_dropout_prob=0.0)
    frame = plane_frame(z, 640, 480)
    depth, kind = DepthSensor(cfg).measure_with_kind(frame, np.random.default_rng(0))
    inner = depth[:, frame.width // 4:]  # away from the left band the right imager cannot see
    vals = inner[inner > 0]
    f_match = frame.K[0, 0] * DepthSensor(cfg).match_scale(frame.width)  # noise at the native matching focal
    expected = z ** 2 * cfg.subpixel_std / (f_match * cfg.baseline)
    assert vals.size > 0.9 * inner.size
    assert abs(vals.std() / expected - 1) < 0.05
    assert abs(np.median(vals) - z) < 0.2 * expected


def test_tof_noise_follows_nguyen_law():
    cfg = sensor_config("tof", depth_unit=0.0, opaque_dropout_prob=0.0, signal_range=1e6)
    for z in (1.0, 3.0):
        depth = DepthSensor(cfg).measure(plane_frame(z, 640, 480), np.random.default_rng(1))
        expected = cfg.tof_noise_a + cfg.tof_noise_b * (z - cfg.tof_noise_z0) ** 2
        assert abs(depth[depth > 0].std() / expected - 1) < 0.05


@pytest.mark.parametrize("preset", PHYSICAL)
def test_range_limits_zero_out(preset):
    # noise off, so the range cut is tested exactly (far-range stereo noise is metres)
    cfg = sensor_config(preset, subpixel_std=0.0, tof_noise_a=0.0, tof_noise_b=0.0, opaque_dropout_prob=0.0,
                        signal_range=1e6)
    sensor = DepthSensor(cfg)
    for z in (0.9 * cfg.min_range, cfg.max_range * 1.1):
        assert (sensor.measure(plane_frame(z), np.random.default_rng(0)) == 0).all(), z
    z = 0.5 * (cfg.min_range + min(cfg.max_range, 4.0))
    inside = sensor.measure(plane_frame(z), np.random.default_rng(0))
    assert np.mean(inside > 0) > 0.7 and np.allclose(inside[inside > 0], z, rtol=0.01)


@pytest.mark.parametrize("preset", PHYSICAL)
def test_leakage_through_glass_pane_returns_behind(preset):
    frame = region_frame(3.0, 1.0, "transparent")
    depth, kind = _measure(preset, frame, glass_leak_prob=1.0, glass_surface_prob=0.0, flying_prob=0.0,
                           glass_edge_prob=0.0, glass_edge_contrast=0.0)
    pane = frame.mask("transparent")
    leak = pane & (kind == LEAK)
    assert leak.sum() > 0.95 * pane.sum()
    assert abs(np.median(depth[leak]) - 3.0) < 0.05
    # in default settings a frontal pane still mostly leaks or drops, seldom returns glass
    depth, kind = _measure(preset, frame)
    assert np.mean(kind[pane] == SURFACE) < 0.5


def test_glass_outcomes_come_in_blobs():
    frame = region_frame(3.0, 1.0, "transparent", box=(0.0, 1.0, 0.0, 1.0))
    _, kind = _measure("d435", frame, glass_leak_prob=0.5, glass_surface_prob=0.0, flying_prob=0.0,
                       lateral_jitter_px=0.0, occlusion_holes=False)
    leak = (kind == LEAK).astype(float)
    changes = np.mean(leak[:, 1:] != leak[:, :-1])
    assert 0.3 < leak.mean() < 0.7
    assert changes < 0.1  # salt-and-pepper at p = 0.5 would change on ~50% of neighbours


@pytest.mark.parametrize("preset", PHYSICAL)
def test_mirror_returns_virtual_depth(preset):
    frame = region_frame(2.0, 1.5, "mirror", z_mirror=4.0)
    depth, kind = _measure(preset, frame, mirror_virtual_prob=1.0)
    mirror = frame.mask("mirror")
    virt = mirror & (kind == MIRROR_VIRTUAL)
    assert virt.sum() > 0.9 * mirror.sum()
    assert abs(np.median(depth[virt]) - 4.0) < 0.05
    _, kind = _measure(preset, frame, mirror_virtual_prob=0.0)
    assert (kind[mirror] == DROPOUT).all()


def test_stereo_occlusion_hole_left_of_foreground():
    z_fg, z_bg = 0.6, 2.0
    frame = region_frame(z_bg, z_fg, "opaque", box=(0.4, 0.6, 0.3, 0.7))
    cfg = sensor_config("d435", opaque_dropout_prob=0.0, flying_prob=0.0, lateral_jitter_px=0.0)
    depth = DepthSensor(cfg).measure(frame, np.random.default_rng(0))
    row = depth[frame.height // 2]
    u0, u1 = int(0.4 * frame.width), int(0.6 * frame.width)
    width = frame.K[0, 0] * cfg.baseline * (1 / z_fg - 1 / z_bg)
    hole = np.flatnonzero(row[:u0] == 0)
    hole = hole[hole > frame.K[0, 0] * cfg.baseline / z_bg + 2]  # skip the left image band
    assert abs(hole.size - width) <= 2 and hole.max() == u0 - 1
    assert (row[u1:u1 + int(width)] > 0).all()  # the right side of the box is visible


def test_specular_metal_drops_near_normal():
    frame = region_frame(2.0, 1.0, "specular", box=(0.45, 0.55, 0.4, 0.6))
    spec = frame.mask("specular")
    inner = spec & np.roll(spec, 3, 0) & np.roll(spec, -3, 0) & np.roll(spec, 3, 1) & np.roll(spec, -3, 1)
    _, kind = _measure("d435", frame, specular_dropout_prob=0.0, specular_lobe_deg=15.0)
    assert (kind[inner] == DROPOUT).all()  # a frontal metal plate sits inside the highlight lobe
    _, kind = _measure("d435", frame, specular_dropout_prob=0.0, specular_lobe_deg=0.0)
    assert np.mean(kind[inner] == SURFACE) > 0.9  # outside the lobe and not grazing: returns


def test_incidence_and_fresnel():
    frame = plane_frame(2.0, 64, 48)
    cos = incidence_cos(frame.depth, frame.K)
    # for a fronto-parallel plane cos is the ray's angle to the optical axis
    K = frame.K
    u = (np.arange(64) + 0.5 - K[0, 2]) / K[0, 0]
    v = (np.arange(48) + 0.5 - K[1, 2]) / K[1, 1]
    expected = 1 / np.sqrt(1 + u[None, :] ** 2 + v[:, None] ** 2)
    assert np.allclose(cos, expected, atol=1e-5)
    assert np.isclose(fresnel_reflectance(np.array([1.0]), 1.5)[0], 0.04, atol=1e-4)
    assert fresnel_reflectance(np.array([0.01]), 1.5)[0] > 0.9


def test_smooth_field_is_unit_normal():
    g = np.stack([smooth_normal(np.random.default_rng(i), (60, 100), 8.0) for i in range(200)])
    assert abs(g.mean()) < 0.05 and abs(g.std() - 1) < 0.05


def test_matching_width_sets_the_noise_focal():
    frame = plane_frame(2.0, 640, 480)
    stds = []
    for width in (640.0, 1280.0):
        cfg = sensor_config("d435", matching_width=width, disparity_step=0.0, depth_unit=0.0,
                            opaque_dropout_prob=0.0, opaque_textureless_prob=0.0, opaque_grazing_deg=90.0)
        depth = DepthSensor(cfg).measure(frame, np.random.default_rng(0))[:, 200:]
        stds.append(depth[depth > 0].std())
    assert abs(stds[0] / stds[1] - 2.0) < 0.1  # twice the focal, half the depth noise


def test_stereo_noise_is_correlated_over_the_window():
    cfg = sensor_config("d435", disparity_step=0.0, depth_unit=0.0, opaque_dropout_prob=0.0,
                        opaque_textureless_prob=0.0, matching_width=424.0, match_window_px=9.0)
    depth = DepthSensor(cfg).measure(plane_frame(2.0), np.random.default_rng(0))[40:200, 150:400]
    e = depth - depth.mean()
    corr = lambda k: np.mean(e[:, k:] * e[:, :-k]) / np.mean(e * e)  # noqa: E731
    assert corr(1) > 0.5 and abs(corr(12)) < 0.1  # window 9 px: neighbours agree, far pixels do not


def _glass_only(**overrides):
    base = dict(glass_surface_prob=0.0, flying_prob=0.0, lateral_jitter_px=0.0, occlusion_holes=False,
                opaque_dropout_prob=0.0, opaque_textureless_prob=0.0, matching_width=424.0, match_window_px=9.0,
                subpixel_std=0.0, disparity_step=0.0)
    return {**base, **overrides}


def test_window_blend_pulls_leaks_near_glass_edges_to_the_glass():
    frame = region_frame(3.0, 1.0, "transparent")
    pane = frame.mask("transparent")
    inner = pane.copy()
    for axis in (0, 1):
        for k in (-8, 8):
            inner &= np.roll(pane, k, axis)
    rim = pane & ~np.roll(pane, 1, 1)  # the pane's left column
    depth, kind = _measure("d435", frame, **_glass_only(glass_leak_prob=1.0, glass_edge_prob=0.0,
                                                         glass_edge_contrast=6.0))
    assert (kind[pane] == LEAK).mean() > 0.95
    assert np.allclose(depth[inner], 3.0, rtol=0.02)  # beyond half a window: pure leakage
    assert (depth[rim] < 1.5).all()  # at the edge the window sees the edge: b = 1/7 of the way back
    plain, _ = _measure("d435", frame, **_glass_only(glass_leak_prob=1.0, glass_edge_prob=0.0, glass_edge_contrast=0.0))
    assert np.allclose(plain[pane], 3.0, rtol=0.02)


def test_glass_edges_return_the_glass_surface():
    frame = region_frame(3.0, 1.0, "transparent")
    pane = frame.mask("transparent")
    _, kind = _measure("d435", frame, **_glass_only(glass_leak_prob=0.0, glass_edge_prob=1.0))
    surface = pane & (kind == SURFACE)
    edge_dist = glass_edge_distance(frame.depth, pane)
    assert surface.any() and (edge_dist[surface] <= 4.5 + 1e-6).all()  # half of a 9 px window
    assert (kind[pane & (edge_dist > 4.5)] == DROPOUT).all()


@pytest.mark.parametrize("glass_z, fade", [(1.0, 1.0), (1.3, 1.0), (2.6, 0.25), (3.9, 1.0 / 9.0)])
def test_glass_edges_fade_beyond_the_edge_range(glass_z, fade):
    frame = region_frame(glass_z + 3.0, glass_z, "transparent")
    pane = frame.mask("transparent")
    band = pane & (glass_edge_distance(frame.depth, pane) <= 4.5)
    counts = []
    for seed in range(12):
        _, kind = _measure("d435", frame, seed, **_glass_only(glass_leak_prob=0.0, glass_edge_prob=0.5,
                                                              glass_edge_range=1.3, glass_edge_falloff=2.0))
        counts.append((kind[band] == SURFACE).mean())
    assert np.mean(counts) == pytest.approx(0.5 * fade, abs=0.04)  # p_edge (1.3 / z)^2 beyond 1.3 m


def test_edge_fading_leaves_nearer_glass_bit_identical():
    frame = tabletop_glass_frame(np.random.default_rng(3))  # glassware at 0.5-1.0 m
    plain = _measure("d435", frame, seed=5)
    faded = _measure("d435", frame, seed=5, glass_edge_range=1.3, glass_edge_falloff=8.0)
    assert np.array_equal(plain[0], faded[0]) and np.array_equal(plain[1], faded[1])
    far = _measure("d435", frame, seed=5, glass_edge_range=0.3, glass_edge_falloff=8.0)
    assert not np.array_equal(plain[1], far[1])  # the same glass fades once the range is nearer


def test_edge_fading_also_weakens_the_window_blend():
    frame = region_frame(6.0, 2.6, "transparent")
    rim = frame.mask("transparent") & ~np.roll(frame.mask("transparent"), 1, 1)
    blend = _glass_only(glass_leak_prob=1.0, glass_edge_prob=0.0, glass_edge_contrast=6.0)
    near, _ = _measure("d435", frame, **blend, glass_edge_range=math.inf)
    faded, _ = _measure("d435", frame, **blend, glass_edge_range=1.3, glass_edge_falloff=2.0)
    w = 1.0 - glass_edge_distance(frame.depth, frame.mask("transparent"))[rim] / 4.5

    def blended(kappa):  # disparity blend (1 - b) / z_glass + b / z_behind, b = 1 / (1 + kappa w)
        b = 1.0 / (1.0 + kappa * w)
        return 1.0 / ((1.0 - b) / 2.6 + b / 6.0)

    assert np.allclose(near[rim], blended(6.0), rtol=0.01)
    assert np.allclose(faded[rim], blended(6.0 * (1.3 / 2.6) ** 2), rtol=0.01)  # kappa 6 -> 1.5


def _tilted_plane(angle_deg: float, width: int = 424, height: int = 240) -> Frame:
    """A plane through (0, 0, 2 m) whose normal leans angle_deg away from the optical axis (about x)."""
    K = intrinsics(width, height, 58.0)
    a = np.radians(angle_deg)
    n = np.array([0.0, -np.sin(a), np.cos(a)])
    v = (np.arange(height) + 0.5 - K[1, 2]) / K[1, 1]
    u = (np.arange(width) + 0.5 - K[0, 2]) / K[0, 0]
    dot = n[0] * u[None, :] + n[1] * v[:, None] + n[2]
    with np.errstate(divide="ignore"):
        depth = np.where(dot > 1e-3, 2.0 * n[2] / dot, np.inf)
    return make_frame(depth, np.where(np.isfinite(depth), CLASS_INDEX["opaque"], -1), K)


def test_opaque_dropout_grows_at_grazing_incidence():
    cfg = sensor_config("d435", opaque_dropout_prob=0.0, opaque_textureless_prob=0.0, opaque_grazing_deg=70.0,
                        occlusion_holes=False, flying_prob=0.0, lateral_jitter_px=0.0)
    frame = _tilted_plane(86.0)
    kind = DepthSensor(cfg).measure_with_kind(frame, np.random.default_rng(0))[1]
    theta = np.degrees(np.arccos(incidence_cos(frame.depth, frame.K)))
    in_range = (frame.depth > 0.4) & (frame.depth < 8.0)
    drop = kind == DROPOUT
    frontal = DepthSensor(cfg).measure_with_kind(plane_frame(2.0), np.random.default_rng(0))[1]
    assert np.mean(frontal == DROPOUT) < 0.01
    for lo, hi in ((75, 80), (80, 85)):  # follows the ramp from 70 deg (0) to 90 deg (1)
        band = in_range & (theta >= lo) & (theta < hi)
        assert band.sum() > 2000
        assert abs(drop[band].mean() - np.clip((theta[band] - 70) / 20, 0, 1).mean()) < 0.12


def test_opaque_dropout_follows_texture_and_range():
    cfg = sensor_config("d435", opaque_dropout_prob=0.0, opaque_textureless_prob=0.5, projector_range=3.0,
                        opaque_grazing_deg=90.0, occlusion_holes=False)
    def drop_share(z, textured):
        frame = plane_frame(z)
        if textured:
            frame.rgb[:] = np.random.default_rng(0).integers(0, 256, frame.rgb.shape, dtype=np.uint8)
        kind = DepthSensor(cfg).measure_with_kind(frame, np.random.default_rng(1))[1]
        return np.mean(kind == DROPOUT)
    flat_far = drop_share(4.0, False)
    assert 0.3 < flat_far < 0.7  # no passive texture, projector pattern washed out: the full chance
    assert drop_share(4.0, True) < 0.02  # passive texture: the matcher locks
    assert drop_share(0.6, False) < 0.1  # close: the projected pattern textures it


def test_fast_helpers_match_references():
    from scipy.special import ndtr

    x = np.linspace(-6, 6, 10001).astype(np.float32)
    assert np.abs(normal_cdf(x) - ndtr(x.astype(np.float64))).max() < 2e-4
    n = normal_f32(np.random.default_rng(0), (400, 500))
    assert n.dtype == np.float32 and abs(n.mean()) < 0.01 and abs(n.std() - 1) < 0.01
    assert abs(np.mean(np.abs(n) > 1.96) - 0.05) < 0.003
    z = np.random.default_rng(1).uniform(0.5, 3.0, (60, 80)).astype(np.float32)
    z[5, 5], z[7, 9] = np.nan, np.inf
    with np.errstate(invalid="ignore"):
        ref_h = np.abs(z[:, 1:] - z[:, :-1]) > 0.05 * np.minimum(z[:, 1:], z[:, :-1])
        ref_v = np.abs(z[1:] - z[:-1]) > 0.05 * np.minimum(z[1:], z[:-1])
    jh, jv = depth_edges(z, 0.05)
    assert (jh != ref_h).sum() <= 2 and (jv != ref_v).sum() <= 2  # float rounding at the threshold only


def test_stereo_occlusion_matches_full_suffix_minimum():
    """The running-minimum shortcut equals the exact definition (a minimum over every pixel to the right)."""
    rng = np.random.default_rng(4)
    frame = tabletop_glass_frame(rng)
    target = frame.depth.astype(np.float32)
    sensor = DepthSensor(sensor_config("d435"))
    fast = sensor._stereo_occluded(target.copy(), frame.K)
    disp = np.where(np.isfinite(target), frame.K[0, 0] * 0.05 / target, 0.0)
    xr = np.arange(target.shape[1])[None, :] + 0.5 - disp
    right_min = np.full_like(xr, np.inf)
    right_min[:, :-1] = np.minimum.accumulate(xr[:, ::-1], axis=1)[:, ::-1][:, 1:]
    exact = (right_min < xr + 0.5) | (xr < 0)
    assert np.mean(fast != exact) < 1e-4


# -- rendered worlds ---------------------------------------------------------------


def _render(world_name: str, seed: int, view: int = 0):
    mujoco = pytest.importorskip("mujoco")
    from sim.camera import CameraSpec
    from sim.render import MujocoRenderer
    from worlds import build_world

    world = build_world(world_name, seed)
    data = mujoco.MjData(world.model)
    mujoco.mj_forward(world.model, data)
    renderer = MujocoRenderer(world.model, CameraSpec(424, 240, 58.0))
    try:
        return renderer.render(data, world.views[view])
    finally:
        renderer.close()


def test_d435_on_rendered_glass_door():
    frame = _render("glass_door", 0)
    depth, kind = _measure("d435", frame, seed=0)
    tr, z = frame.mask("transparent"), frame.depth
    assert tr.sum() > 1000
    wrong = (depth[tr] == 0) | (np.abs(depth[tr] - z[tr]) > 0.1 * z[tr])
    assert wrong.mean() >= 0.8
    assert np.mean(kind[tr] == LEAK) > max(np.mean(kind[tr] == DROPOUT), np.mean(kind[tr] == SURFACE))
    op = frame.mask("opaque") & (z >= 0.3) & (z <= 3.0)
    ok = depth[op] > 0
    assert ok.mean() >= 0.9
    assert np.median(np.abs(depth[op][ok] - z[op][ok]) / z[op][ok]) <= 0.02
    # same seed, same frame: bit-identical
    again, kind2 = _measure("d435", frame, seed=0)
    assert again.tobytes() == depth.tobytes() and kind2.tobytes() == kind.tobytes()


def _study_rows(seeds):
    from experiments.calibration.real import study_rows
    from worlds import STUDY_WORLDS

    return study_rows(STUDY_WORLDS, seeds, "d435")


def test_study_scene_acceptance_few_seeds():
    """d435 on the rendered study scenes (views[0] and a closer view), seeds 0-1."""
    from experiments.calibration.real import format_study

    rows = _study_rows(range(2))
    assert {r["scene"] for r in rows} == {"glass_door", "glass_partition", "glass_obstacles"}
    assert all(r["ideal_exact"] for r in rows)
    assert all(r["passes"] for r in rows), format_study(rows)


@pytest.mark.slow
def test_study_scene_acceptance_seeds_0_to_9():
    from experiments.calibration.real import format_study

    rows = _study_rows(range(10))
    assert len(rows) == 6 and all(r["frames"] == 10 for r in rows)
    assert all(r["passes"] for r in rows), format_study(rows)


def test_tabletop_calibration_in_real_range():
    """Simulated d435 on every view of 3 tabletop_glassware worlds vs the 4 real ClearGrasp frames."""
    from experiments.calibration.real import compare, format_table, real_stats, sim_stats
    from experiments.commands.calibrate_real import world_frames

    frames = world_frames(3, 0)
    sensor = DepthSensor(sensor_config("d435"))
    depths = [sensor.measure(f, np.random.default_rng([0, i, 0x5E45])) for i, f in enumerate(frames)]
    rows = compare(real_stats(), sim_stats(frames, depths))
    assert all(r["in_range"] for r in rows if r["sensor_stat"]), format_table(rows)


def test_overrides_take_the_fields_number_type():
    """CLI overrides arrive as floats: an integer field gets an int, a float field keeps a float."""
    from sim.sensors import pbr_config

    assert type(pbr_config("d435-pbr", spp=4.0).spp) is int
    assert type(sensor_config("d435", glass_edge_prob=0).glass_edge_prob) is float
    with pytest.raises(ValueError, match="spp"):
        pbr_config("d435-pbr", spp=4.5)
