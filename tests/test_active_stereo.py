"""The physically based active-stereo sensor: the matcher on synthetic dot images
with known disparity, the left-right check, configs, and `d435-pbr` rendered on
the glass_door world (acceptance: glass reads the background or nothing; opaque
walls within 0.3-3 m have median AbsRel <= 3%)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sim.sensors.active_stereo_config import PBR_PRESETS, ActiveStereoConfig, pbr_config
from sim.sensors.stereo_match import (MatcherParams, block_median, disparity_to_depth, dot_pattern, lr_consistent,
                                      match)

H, W = 120, 240  # synthetic images (px)
SUPER = 4


def _texture(seed: int, width: int = W + 64) -> np.ndarray:
    """A fine dot texture, SUPER x the image resolution, one dot per ~12 image px."""
    return dot_pattern(np.random.default_rng(seed), (H, width), H * width // 12, supersample=SUPER, dot_sigma=0.5)


def _image(texture: np.ndarray, shift: float, gain: float = 300.0) -> np.ndarray:
    """The texture moved `shift` image px to the left, area-sampled to (H, W), 8-bit."""
    M = np.float32([[1, 0, -shift * SUPER], [0, 1, 0]])
    moved = cv2.warpAffine(texture, M, (texture.shape[1], texture.shape[0]), flags=cv2.INTER_LINEAR)
    small = cv2.resize(moved, (texture.shape[1] // SUPER, texture.shape[0] // SUPER), interpolation=cv2.INTER_AREA)
    return np.clip(np.rint(small[:, :W] * gain), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("disparity", [4.3, 9.5, 17.8])
def test_matcher_recovers_known_disparity_and_depth(disparity):
    tex = _texture(1)
    left, right = _image(tex, 0.0), _image(tex, disparity)
    d = match(left, right, MatcherParams(num_disparities=32))
    valid = np.isfinite(d)
    assert valid.mean() > 0.6
    err = np.abs(d[valid] - disparity)
    assert np.median(err) < 0.1 and np.percentile(err, 95) < 0.5
    f, baseline = 433.0, 0.05
    z = disparity_to_depth(d, f, baseline)
    assert np.nanmedian(np.abs(z - f * baseline / disparity)) / (f * baseline / disparity) < 0.02


def test_only_the_left_band_is_invalid():
    """A left-referenced matcher cannot search the first num_disparities columns (the
    D435's documented left invalid band); the right edge, seen by both imagers, is measured."""
    tex = _texture(3)
    left, right = _image(tex, 0.0), _image(tex, 6.0)
    d = match(left, right, MatcherParams(num_disparities=32))
    assert np.isfinite(d[:, :32]).mean() < 0.05
    assert np.isfinite(d[:, -32:]).mean() > 0.6


def test_subpixel_refinement_removes_pixel_locking():
    tex = _texture(2)
    left, right = _image(tex, 0.0), _image(tex, 7.5)  # half-pixel: SGBM's worst case
    raw = match(left, right, MatcherParams(num_disparities=16, refine_iters=0))
    refined = match(left, right, MatcherParams(num_disparities=16))
    assert abs(np.nanmedian(refined) - 7.5) < abs(np.nanmedian(raw) - 7.5) + 1e-6
    assert abs(np.nanmedian(refined) - 7.5) < 0.05


def test_lr_check_removes_occluded_pixels():
    """A near square (disparity 20) over a far background (disparity 5): the band just
    left of the square is seen by the left imager only and must come out invalid."""
    bg, fg = _texture(3), _texture(4)
    x0, x1, y0, y1 = 120, 180, 30, 90

    def view(shift_bg: float, shift_fg: float) -> np.ndarray:
        img = _image(bg, shift_bg)
        front = _image(fg, shift_fg)
        lo, hi = int(round(x0 - shift_fg)), int(round(x1 - shift_fg))
        img[y0:y1, lo:hi] = front[y0:y1, lo:hi]
        return img

    left, right = view(0.0, 0.0), view(5.0, 20.0)
    band = (slice(y0 + 5, y1 - 5), slice(x0 - 13, x0 - 2))  # left-only pixels (15 px wide)
    checked = match(left, right, MatcherParams(num_disparities=32))
    unchecked = match(left, right, MatcherParams(num_disparities=32, lr_max_diff=-1.0))
    assert np.isfinite(checked[band]).mean() < 0.2
    assert np.isfinite(checked[band]).mean() < np.isfinite(unchecked[band]).mean()
    inside = checked[y0 + 5:y1 - 5, x0 + 5:x1 - 5]
    assert np.nanmedian(np.abs(inside - 20.0)) < 0.1


def test_lr_consistent_by_hand():
    d_left = np.array([[np.nan, 2.0, 2.0, 3.0]], np.float32)
    d_right = np.array([[2.0, 2.5, 0.0, 0.0]], np.float32)
    # x=1 maps to 1-2=-1 (outside); x=2 -> 0 (2.0 ok); x=3 -> 0 (|3 - 2| = 1 ok at 1.0)
    assert lr_consistent(d_left, d_right, 1.0).tolist() == [[False, False, True, True]]
    assert lr_consistent(d_left, d_right, 0.5).tolist() == [[False, False, True, False]]


def test_block_median_needs_half_the_block():
    x = np.array([[1.0, 3.0, np.nan, np.nan], [2.0, np.nan, np.nan, 5.0]], np.float32)
    out = block_median(x, 2)
    assert out.shape == (1, 2) and out[0, 0] == 2.0 and np.isnan(out[0, 1])
    with pytest.raises(ValueError, match="multiple of 2"):
        block_median(np.zeros((3, 4), np.float32), 2)


def test_dot_pattern_is_seeded():
    a = dot_pattern(np.random.default_rng(5), (40, 60), 300)
    b = dot_pattern(np.random.default_rng(5), (40, 60), 300)
    assert a.shape == (120, 180) and a.dtype == np.float32 and np.array_equal(a, b)
    assert 0.0 <= a.min() and a.max() <= 1.0
    assert not np.array_equal(a, dot_pattern(np.random.default_rng(6), (40, 60), 300))
    with pytest.raises(ValueError, match="dots=0"):
        dot_pattern(np.random.default_rng(0), (4, 4), 0)


def test_pbr_presets_and_validation():
    assert set(PBR_PRESETS) >= {"d435-pbr", "d455-pbr"}
    assert pbr_config("d435-pbr").baseline == 0.05 and pbr_config("d455-pbr").baseline == 0.095
    assert pbr_config("d435-pbr", spp=4).spp == 4
    with pytest.raises(ValueError, match="unknown physically based sensor preset 'd999-pbr'"):
        pbr_config("d999-pbr")
    with pytest.raises(ValueError, match="unknown ActiveStereoConfig field.*'sppp'"):
        pbr_config("d435-pbr", sppp=4)
    with pytest.raises(ValueError, match=r"ActiveStereoConfig.spp=0 outside the allowed range \[1, 4096\]"):
        ActiveStereoConfig(spp=0)
    with pytest.raises(ValueError, match="ActiveStereoConfig.block_size=8"):
        ActiveStereoConfig(block_size=8)
    with pytest.raises(ValueError, match="min_range=3.0 must be below max_range=2.0"):
        ActiveStereoConfig(min_range=3.0, max_range=2.0)
    with pytest.raises(ValueError, match="dots=1.5 is not an integer"):
        ActiveStereoConfig(dots=1.5)
    assert pbr_config("d435-pbr").to_dict()["preset"] == "d435-pbr"


def test_frame_presets_point_to_the_pbr_ones():
    from sim.sensors import DepthSensor, sensor_config
    from sim.sensors.active_stereo import ActiveStereoSensor

    with pytest.raises(ValueError, match="physically based.*ActiveStereoSensor"):
        sensor_config("d435-pbr")
    with pytest.raises(ValueError, match="d435-pbr"):
        sensor_config("kinect")  # the message lists the pbr presets too
    with pytest.raises(ValueError, match="needs a SensorConfig"):
        DepthSensor(pbr_config("d435-pbr"))
    with pytest.raises(ValueError, match="needs an ActiveStereoConfig"):
        ActiveStereoSensor(sensor_config("d435"))


# -- rendered: needs mitsuba with a JIT variant ---------------------------------------

@pytest.fixture(scope="module")
def glass_door(jit_variant):
    """glass_door seed 0, views[0] (the robot camera facing the door): MuJoCo truth,
    d435-pbr depth with seed 0 twice and with seed 1."""
    import mujoco

    from sim.camera import CameraSpec
    from sim.render import MujocoRenderer
    from sim.sensors.active_stereo import ActiveStereoSensor
    from worlds import build_world

    world = build_world("glass_door", 0)
    data = mujoco.MjData(world.model)
    mujoco.mj_forward(world.model, data)
    camera = CameraSpec(424, 240)
    renderer = MujocoRenderer(world.model, camera)
    try:
        frame = renderer.render(data, world.views[0])
    finally:
        renderer.close()
    sensor = ActiveStereoSensor(pbr_config("d435-pbr"))
    depths = [sensor.measure_scene(world.model, data, world.views[0], camera, np.random.default_rng(s))
              for s in (0, 0, 1)]
    return frame, depths


def test_d435_pbr_glass_door_acceptance(glass_door):
    frame, (depth, _, _) = glass_door
    assert depth.dtype == np.float32 and depth.shape == frame.depth.shape
    assert np.isfinite(depth).all() and (depth >= 0).all()
    glass = frame.mask("transparent")
    assert glass.sum() > 1000
    behind = frame.depth_behind[glass]
    z = depth[glass]
    background = (z > 0) & (np.abs(z - behind) <= 0.05 * behind)
    missing = z == 0
    assert (background | missing).mean() >= 0.8  # most glass pixels: background or nothing
    truth = frame.depth
    with np.errstate(invalid="ignore"):
        opaque = frame.mask("opaque") & (truth >= 0.3) & (truth <= 3.0) & (depth > 0)
    assert opaque.sum() > 0.5 * (frame.mask("opaque") & (truth >= 0.3) & (truth <= 3.0)).sum()
    absrel = np.abs(depth[opaque] - truth[opaque]) / truth[opaque]
    assert np.median(absrel) <= 0.03


def test_d435_pbr_is_deterministic(glass_door):
    _, (a, b, c) = glass_door
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()


# -- calibrate-sensor ----------------------------------------------------------------

@pytest.mark.parametrize("kw,needle", [({"preset": "kinect"}, "unknown sensor preset 'kinect'"),
                                       ({"against": "d435"}, "--against 'd435'.*d435-pbr"),
                                       ({"seeds": 0}, "--seeds=0"),
                                       ({"scenes": "glass_door,moon"}, "unknown world 'moon'")])
def test_calibrate_sensor_bad_input(kw, needle, tmp_path, command_args):
    from experiments.commands.calibrate_sensor import run

    with pytest.raises(ValueError, match=needle):
        run(command_args("experiments.commands.calibrate_sensor", out=str(tmp_path), **kw))


def test_calibrate_sensor_cli_exit_code(tmp_path, capsys):
    from experiments.cli import main

    assert main(["calibrate-sensor", "--seeds", "0", "--out", str(tmp_path)]) == 2
    assert "--seeds=0" in capsys.readouterr().err


def test_fit_recovers_the_parametric_models_own_parameters():
    """Fitted to its own statistics under other parameters, the parametric sensor
    comes back to the parameters that made them (cheap synthetic frames)."""
    from experiments.calibration.fit import FrameGroup, fit_parametric, mean_stats, measure_parametric
    from experiments.calibration.real import SIM_RANGE
    from sim.sensors import sensor_config
    from sim.sensors.synthetic import tabletop_glass_frame

    frames = [tabletop_glass_frame(np.random.default_rng([9, i])) for i in range(4)]
    made = sensor_config("d435", glass_leak_prob=0.3, glass_edge_prob=0.6)
    target = mean_stats(frames, measure_parametric(made, frames, seed=3), SIM_RANGE)
    grid = {"glass_leak_prob": (0.1, 0.3, 0.75), "glass_edge_prob": (0.0, 0.3, 0.6)}
    fit = fit_parametric(sensor_config("d435"), [FrameGroup("synthetic", frames, target, SIM_RANGE)], seed=3,
                         grid=grid)
    assert fit.params == {"glass_leak_prob": 0.3, "glass_edge_prob": 0.6}
    assert fit.loss_after == 0.0 < fit.loss_before
    with pytest.raises(ValueError, match="not SensorConfig fields"):
        fit_parametric(sensor_config("d435"), [], seed=0, grid={"glass_leakk": (0.1,)})


@pytest.mark.slow
def test_calibrate_sensor_end_to_end(tmp_path, capsys, jit_variant, command_args):
    import json

    from experiments.commands.calibrate_sensor import run

    assert run(command_args("experiments.commands.calibrate_sensor", out=str(tmp_path), seeds=1,
                            scenes="glass_door,tabletop_glassware")) == 0
    out = capsys.readouterr().out
    assert "pbr" in out and "before" in out and "after" in out and "real" in out
    saved = json.loads((tmp_path / "calibrate_sensor.json").read_text())
    assert saved["against"] == "d435-pbr" and "glass_leak_prob" in saved["fitted"]


@pytest.mark.slow
def test_d455_pbr_opaque_accuracy(jit_variant):
    import mujoco

    from sim.camera import CameraSpec
    from sim.render import MujocoRenderer
    from sim.sensors.active_stereo import ActiveStereoSensor
    from worlds import build_world

    world = build_world("glass_partition", 0)
    data = mujoco.MjData(world.model)
    mujoco.mj_forward(world.model, data)
    camera = CameraSpec(424, 240)
    renderer = MujocoRenderer(world.model, camera)
    frame = renderer.render(data, world.views[0])
    renderer.close()
    depth = ActiveStereoSensor(pbr_config("d455-pbr")).measure_scene(world.model, data, world.views[0], camera,
                                                                     np.random.default_rng(0))
    with np.errstate(invalid="ignore"):
        opaque = frame.mask("opaque") & (frame.depth >= 0.6) & (frame.depth <= 4.0) & (depth > 0)
    absrel = np.abs(depth[opaque] - frame.depth[opaque]) / frame.depth[opaque]
    assert opaque.sum() > 1000 and np.median(absrel) <= 0.03


def test_glass_scatter_puts_the_pattern_on_the_glass(jit_variant):
    """Dust on glass: the IR image brightens on the glass door, hardly anywhere else."""
    import mujoco

    from sim.camera import CameraSpec
    from sim.render import MujocoRenderer
    from sim.sensors.active_stereo import ActiveStereoSensor
    from worlds import build_world
    from worlds.optics import CLASS_INDEX

    world = build_world("glass_door", 0)
    data = mujoco.MjData(world.model)
    mujoco.mj_forward(world.model, data)
    camera = CameraSpec(212, 120)
    T = world.views[0].copy()
    T[0, 3] = world.params["layout"]["divider_x"] - 1.2
    renderer = MujocoRenderer(world.model, camera)
    glass = renderer.render(data, T).classes == CLASS_INDEX["transparent"]
    renderer.close()
    images = {s: ActiveStereoSensor(pbr_config("d435-pbr", glass_scatter=s)).render_ir(
        world.model, data, T, camera.K, camera.width, camera.height, seed=1)[0] for s in (0.0, 0.1)}
    clean, dusty = images[0.0], images[0.1]
    assert glass.mean() > 0.2
    assert dusty[glass].mean() > 3.0 * clean[glass].mean()
    assert dusty[~glass].mean() == pytest.approx(clean[~glass].mean(), rel=0.01)
    with pytest.raises(ValueError, match="glass_scatter=0.9 outside"):
        pbr_config("d435-pbr", glass_scatter=0.9)


# -- calibrate-pbr --------------------------------------------------------------------

PBR_SWEEP = ("--sweep", "glass_scatter=0,0.05")

def test_parse_sweep():
    from experiments.commands.calibrate_pbr import parse_sweep

    assert parse_sweep("glass_scatter=0,0.05") == ("glass_scatter", [0.0, 0.05])
    for bad in ("glass_scatter", "glass_scatter=", "=0.1", "glass_scatter=a,b"):
        with pytest.raises(ValueError, match="--sweep"):
            parse_sweep(bad)


@pytest.mark.parametrize("kw,needle", [({"preset": "d435"}, "--preset 'd435'"),
                                       ({"sweep": "glass_scater=0.1"}, "unknown ActiveStereoConfig field"),
                                       ({"sweep": "glass_scatter=0.1,0.9"}, "glass_scatter=0.9 outside"),
                                       ({"seeds": 0}, "--seeds=0")])
def test_calibrate_pbr_bad_input_writes_nothing(kw, needle, tmp_path, command_args):
    from experiments.commands.calibrate_pbr import run

    out = tmp_path / "out"
    with pytest.raises(ValueError, match=needle):
        run(command_args("experiments.commands.calibrate_pbr", PBR_SWEEP, out=str(out), **kw))
    assert not out.exists()


def test_calibrate_pbr_cli_exit_code(tmp_path, capsys):
    from experiments.cli import main

    assert main(["calibrate-pbr", "--sweep", "spp=0", "--out", str(tmp_path / "o")]) == 2
    assert "spp=0" in capsys.readouterr().err


@pytest.mark.slow
def test_calibrate_pbr_end_to_end(tmp_path, capsys, jit_variant, command_args):
    import json

    from experiments.commands.calibrate_pbr import run

    assert run(command_args("experiments.commands.calibrate_pbr", PBR_SWEEP, out=str(tmp_path), seeds=1)) == 0
    out = capsys.readouterr().out
    assert "nearest the real frames: glass_scatter=" in out and "real mean" in out
    saved = json.loads((tmp_path / "calibrate_pbr.json").read_text())
    assert [r["value"] for r in saved["rows"]] == [0.0, 0.05] and saved["best"] in (0.0, 0.05)
