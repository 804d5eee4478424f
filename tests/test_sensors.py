"""Depth-sensor models on hand-built frames with known geometry."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from sim.sensors import (DROPOUT, LEAK, MIRROR_VIRTUAL, PRESETS, SURFACE, DepthSensor, SensorConfig,
                         sensor_config)
from sim.sensors.fields import fresnel_reflectance, incidence_cos, smooth_normal
from sim.sensors.synthetic import plane_frame, region_frame, tabletop_glass_frame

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
    expected = z ** 2 * cfg.subpixel_std / (frame.K[0, 0] * cfg.baseline)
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
    depth, kind = _measure(preset, frame, glass_leak_prob=1.0, glass_surface_prob=0.0, flying_prob=0.0)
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


def _rendered_glass_door_frame():
    mujoco = pytest.importorskip("mujoco")
    try:
        from sim.render import MujocoRenderer
        from sim.camera import CameraSpec
        from worlds.study_scenes import glass_door_scene
    except ImportError as exc:  # other helpers' modules not written yet
        pytest.skip(f"renderer or glass_door world missing: {exc}")
    world = glass_door_scene(0)
    data = mujoco.MjData(world.model)
    mujoco.mj_forward(world.model, data)
    renderer = MujocoRenderer(world.model, CameraSpec(424, 240))
    try:
        return renderer.render(data, world.views[0])
    finally:
        renderer.close()


def test_d435_on_rendered_glass_door():
    frame = _rendered_glass_door_frame()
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
