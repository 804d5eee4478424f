"""Mitsuba backend: alignment with the MuJoCo renderer, refraction, determinism,
unsupported geoms, the `optigeo render --renderer mitsuba` command."""

import json
import os
import sys

import mujoco
import numpy as np
import pytest
from scipy.ndimage import binary_dilation, binary_erosion

pytest.importorskip("mitsuba", reason="the pbr extra (pip install -e '.[pbr]') is not installed")

from experiments.cli import main  # noqa: E402
from optigeo.frames import read_frame  # noqa: E402
from sim.camera import CameraSpec  # noqa: E402
from sim.mitsuba.render import MitsubaRenderer  # noqa: E402
from sim.mitsuba.scene import choose_variant, load_mitsuba, load_scene, scene_dict  # noqa: E402
from sim.render import MujocoRenderer  # noqa: E402
from worlds import STUDY_WORLDS, build_world  # noqa: E402
from worlds.optics import CLASS_INDEX, GROUP_MIRROR, GROUP_TRANSPARENT  # noqa: E402

SMALL = CameraSpec(160, 90, 58.0)
VARIANTS = ["scalar_rgb"] + (["llvm_ad_rgb"] if choose_variant() == "llvm_ad_rgb" else [])

# Camera at the origin, 1 m up, looking along +y (OpenCV axes: x = +x, y = -z, z = +y).
LOOK_Y = np.eye(4)
LOOK_Y[:3, :3] = np.column_stack([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
LOOK_Y[:3, 3] = [0, 0, 1]
_FACE_CAMERA = [np.cos(np.pi / 4), np.sin(np.pi / 4), 0, 0]  # 90 deg about x: local +z -> world -y


def _spec() -> mujoco.MjSpec:
    s = mujoco.MjSpec()
    s.nuser_geom = 1
    s.visual.global_.offwidth, s.visual.global_.offheight = 1280, 720
    return s


def tiny_world() -> mujoco.MjModel:
    """Infinite floor, walls, glass pane, steel cylinder, mirror facing the camera, sphere, capsule, ellipsoid."""
    s = _spec()
    w = s.worldbody
    G = mujoco.mjtGeom
    w.add_geom(name="floor", type=G.mjGEOM_PLANE, size=[0, 0, 0.1], rgba=[.5, .5, .5, 1], userdata=[0])
    w.add_geom(name="wall", type=G.mjGEOM_BOX, size=[4, 0.1, 3], pos=[0, 5.1, 1], rgba=[.8, .3, .3, 1], userdata=[0])
    w.add_geom(name="back", type=G.mjGEOM_BOX, size=[4, 0.1, 3], pos=[0, -1.1, 1], rgba=[.3, .3, .8, 1], userdata=[0])
    w.add_geom(name="pane", type=G.mjGEOM_BOX, size=[0.6, 0.01, 0.5], pos=[0.9, 3.01, 1.1], rgba=[.6, .8, .9, .3],
               userdata=[CLASS_INDEX["transparent"]], group=GROUP_TRANSPARENT)
    w.add_geom(name="steel", type=G.mjGEOM_CYLINDER, size=[0.15, 0.4], pos=[-1.2, 2.5, 0.4], rgba=[.7, .7, .75, 1],
               userdata=[CLASS_INDEX["specular"]])
    w.add_geom(name="mirror", type=G.mjGEOM_BOX, size=[0.4, 0.4, 0.01], pos=[-0.2, 2.01, 1.2], quat=_FACE_CAMERA,
               rgba=[.9, .9, .9, 1], userdata=[CLASS_INDEX["mirror"]], group=GROUP_MIRROR)
    w.add_geom(name="ball", type=G.mjGEOM_SPHERE, size=[0.2, 0, 0], pos=[0.6, 2.0, 0.4], rgba=[.2, .7, .2, 1],
               userdata=[0])
    w.add_geom(name="pill", type=G.mjGEOM_CAPSULE, size=[0.1, 0.2, 0], pos=[1.4, 2.5, 0.6], rgba=[.7, .6, .2, 1],
               userdata=[0])
    w.add_geom(name="egg", type=G.mjGEOM_ELLIPSOID, size=[0.25, 0.15, 0.1], pos=[-0.7, 1.8, 0.5],
               euler=[30, 20, 50], rgba=[.6, .2, .6, 1], userdata=[0])
    w.add_light(pos=[0, 1, 3], dir=[0, 0, -1], castshadow=False)
    w.add_camera(name="view", pos=[0, 0, 1])
    return s.compile()


def _frames(model, T, camera=SMALL, spp=1, variant=None):
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    raster = MujocoRenderer(model, camera)
    try:
        ref = raster.render(data, T)
    finally:
        raster.close()
    return ref, MitsubaRenderer(model, camera, spp=spp, variant=variant).render(data, T)


def _within_1cm(a, b) -> float:
    both_inf = np.isinf(a) & np.isinf(b)
    with np.errstate(invalid="ignore"):
        close = np.isfinite(a) & np.isfinite(b) & (np.abs(a - b) < 0.01)
    return float(np.mean(close | both_inf))


@pytest.mark.parametrize("world_name", STUDY_WORLDS)
def test_depth_and_masks_align_with_mujoco_on_study_scenes(world_name):
    world = build_world(world_name, 0)
    ref, pbr = _frames(world.model, world.views[0])
    assert _within_1cm(ref.depth, pbr.depth) >= 0.99
    assert np.mean(ref.classes == pbr.classes) >= 0.98
    assert pbr.mask("transparent").any(), "the study view shows glass"
    assert _within_1cm(ref.depth_behind, pbr.depth_behind) >= 0.99


@pytest.mark.parametrize("variant", VARIANTS)
def test_tiny_world_matches_mujoco_exactly(variant):
    ref, pbr = _frames(tiny_world(), LOOK_Y, variant=variant)
    assert pbr.rgb.dtype == np.uint8 and pbr.rgb.shape == (90, 160, 3)
    np.testing.assert_allclose(pbr.T_world_cam, LOOK_Y, atol=1e-12)
    np.testing.assert_array_equal(pbr.K, ref.K)
    assert _within_1cm(ref.depth, pbr.depth) >= 0.99
    assert np.mean(ref.geom == pbr.geom) >= 0.99
    assert np.mean(ref.classes == pbr.classes) >= 0.99
    for name in ("transparent", "mirror", "specular"):
        assert pbr.mask(name).any(), name
    mirror = ref.mask("mirror") & pbr.mask("mirror")
    assert np.all(np.isnan(pbr.depth_mirror[~pbr.mask("mirror")]))
    assert np.mean(np.abs(ref.depth_mirror[mirror] - pbr.depth_mirror[mirror]) < 0.01) >= 0.99
    # first-hit depth is not averaged across edges: every pixel's depth is its geom's ray-cast depth
    finite = np.isfinite(pbr.depth)
    assert np.all(pbr.geom[finite] >= 0) and np.all(pbr.geom[~finite] == -1)


def glass_ball_world(with_ball: bool) -> mujoco.MjModel:
    """A black-and-white checkerboard facing the camera 3 m away, a glass sphere 1.5 m away."""
    s = _spec()
    G = mujoco.mjtGeom
    s.add_texture(name="checker", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                  width=64, height=64, rgb1=[0.95, 0.95, 0.95], rgb2=[0.05, 0.05, 0.05])
    mat = s.add_material(name="board", texrepeat=[3, 3], texuniform=True)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "checker"
    w = s.worldbody
    w.add_geom(name="board", type=G.mjGEOM_PLANE, size=[2.5, 2.5, 0.1], pos=[0, 3, 1], quat=_FACE_CAMERA,
               material="board", userdata=[0])
    if with_ball:
        w.add_geom(name="ball", type=G.mjGEOM_SPHERE, size=[0.45, 0, 0], pos=[0, 1.5, 1], rgba=[0.95, 0.97, 1, 0.3],
                   userdata=[CLASS_INDEX["transparent"]], group=GROUP_TRANSPARENT)
    w.add_light(pos=[0, 1.5, 4], dir=[0, 0.3, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, diffuse=[0.8, 0.8, 0.8], castshadow=False)
    w.add_camera(name="view", pos=[0, 0, 1])
    return s.compile()


def _corr(a, b) -> float:
    a, b = a - a.mean(), b - b.mean()
    return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))


def test_glass_refracts_in_mitsuba_not_in_mujoco():
    camera = CameraSpec(96, 96, 50.0)
    grey = {}
    for with_ball in (True, False):
        ref, pbr = _frames(glass_ball_world(with_ball), LOOK_Y, camera, spp=16)
        grey[with_ball] = (ref.rgb.mean(axis=2), pbr.rgb.mean(axis=2), pbr.mask("transparent"))
    ball = grey[True][2]
    assert ball.sum() > 1000
    inside = binary_erosion(ball, iterations=3)  # the silhouette without its rim
    outside = ~binary_dilation(ball, iterations=3)
    mujoco_inside = _corr(grey[True][0][inside], grey[False][0][inside])
    mitsuba_inside = _corr(grey[True][1][inside], grey[False][1][inside])
    mitsuba_outside = _corr(grey[True][1][outside], grey[False][1][outside])
    assert mujoco_inside > 0.8, mujoco_inside  # alpha blending: the checker shows through unmoved
    assert mitsuba_outside > 0.9, mitsuba_outside  # noise alone keeps the pattern
    assert mitsuba_inside < 0.4, mitsuba_inside  # refraction moves (inverts) it


def test_unsupported_geom_type_names_the_geom():
    s = _spec()
    s.add_hfield(name="terrain", size=[1, 1, 0.2, 0.1], nrow=2, ncol=2, userdata=[0.0, 0.1, 0.2, 0.3])
    s.worldbody.add_geom(name="bumps", type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="terrain", userdata=[0])
    s.worldbody.add_camera(name="view", pos=[0, 0, 1])
    model = s.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with pytest.raises(ValueError, match=r"'bumps'.*HFIELD"):
        scene_dict(model, data, LOOK_Y, SMALL.K, SMALL.width, SMALL.height)


def test_every_converted_geom_is_one_mitsuba_shape():
    model = tiny_world()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    converted = scene_dict(model, data, LOOK_Y, SMALL.K, SMALL.width, SMALL.height)
    scene = load_scene(converted)
    keys = [k for k in converted.scene if k.startswith("geom")]
    assert [s.id() for s in scene.shapes()] == keys
    # cylinder and capsule: body + 2 caps each
    assert len(keys) == model.ngeom + 4
    assert isinstance(converted.scene["geom0_plane"], dict)  # infinite plane -> a large finite rectangle
    assert sorted(set(converted.shape_geoms.tolist())) == list(range(model.ngeom))


@pytest.mark.parametrize("variant", VARIANTS)
def test_same_seed_same_bytes_other_seed_other_noise(variant):
    model = tiny_world()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    camera = CameraSpec(80, 60, 58.0)
    a, b = (MitsubaRenderer(model, camera, spp=4, seed=3, variant=variant).render(data, LOOK_Y) for _ in range(2))
    for name in ("rgb", "depth", "depth_behind", "depth_mirror", "geom", "classes"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
    c = MitsubaRenderer(model, camera, spp=4, seed=4, variant=variant).render(data, LOOK_Y)
    assert c.rgb.tobytes() != a.rgb.tobytes()
    assert c.depth.tobytes() == a.depth.tobytes()


def test_bad_spp_and_missing_mitsuba(monkeypatch):
    model = tiny_world()
    for spp in (0, -1, 5000, 2.5):
        with pytest.raises(ValueError, match="spp"):
            MitsubaRenderer(model, SMALL, spp=spp)
    monkeypatch.setitem(sys.modules, "mitsuba", None)
    with pytest.raises(ImportError, match=r"pip install -e '\.\[pbr\]'"):
        load_mitsuba()


def test_render_command_writes_a_mitsuba_frame(tmp_path):
    out = tmp_path / "frame"
    assert main(["render", "--world", "glass_door", "--out", str(out), "--size", "106x60",
                 "--renderer", "mitsuba", "--spp", "4"]) == 0
    rec = read_frame(out)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["renderer"] == "mitsuba" and meta["spp"] == 4 and meta["variant"] in VARIANTS
    assert rec.rgb.shape == (60, 106, 3) and rec.depth.shape == (60, 106)
    assert rec.masks["transparent"].any() and np.isfinite(rec.depth).mean() > 0.9
    assert (out / "preview.png").is_file()


@pytest.mark.parametrize("argv, message", [
    (["--renderer", "mitsuba", "--spp", "0"], "spp"),
    (["--renderer", "mitsuba", "--spp", "100000"], "spp"),
    (["--spp", "16"], "mitsuba renderer only"),
])
def test_render_command_bad_spp_exit_2(tmp_path, capsys, argv, message):
    out = tmp_path / "frame"
    assert main(["render", "--world", "glass_door", "--out", str(out)] + argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert not out.exists()


def test_variant_falls_back_to_scalar_without_a_working_llvm(monkeypatch):
    import sim.mitsuba.variant as mv

    monkeypatch.setattr(mv, "_llvm_library", lambda: None)
    assert mv.choose_variant.__wrapped__() == "scalar_rgb"
    # the system LLVM 15 makes drjit abort: the probe subprocess dies, this process does not
    bad = "/usr/lib/x86_64-linux-gnu/libLLVM-15.so"
    monkeypatch.setattr(mv, "_llvm_library", lambda: bad if os.path.exists(bad) else "/nonexistent/libLLVM.so")
    assert mv.choose_variant.__wrapped__() == "scalar_rgb"


def test_bsdf_override_no_lights_and_set_bsdf():
    from sim.mitsuba.scene import EMITTER_KEYS, set_bsdf

    model = tiny_world()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    grey = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.5, 0.5, 0.5]}}
    converted = scene_dict(model, data, LOOK_Y, SMALL.K, SMALL.width, SMALL.height, lights=False,
                           bsdf_override={"opaque": grey, "specular": grey})
    assert not [k for k in converted.scene if k.startswith(EMITTER_KEYS)]
    assert converted.scene["geom1_box"]["bsdf"] == grey and converted.scene["geom4_cylinder"]["bsdf"] == grey
    assert converted.scene["geom3_box"]["bsdf"]["type"] == "thindielectric"  # the pane stays glass
    assert converted.scene["geom5_box"]["bsdf"]["type"] == "conductor"  # the mirror was not overridden
    set_bsdf(converted.scene, "geom5_box", grey)
    set_bsdf(converted.scene, "geom8_ellipsoid", {"type": "conductor"})  # an mi.Mesh shape
    shapes = {s.id(): s for s in load_scene(converted).shapes()}
    assert "Diffuse" in str(shapes["geom5_box"].bsdf())
    assert "Conductor" in str(shapes["geom8_ellipsoid"].bsdf())
    with pytest.raises(ValueError, match="bsdf_override"):
        scene_dict(model, data, LOOK_Y, SMALL.K, SMALL.width, SMALL.height, bsdf_override={"glass": grey})


def test_bench_pbr_prints_a_row_per_variant(capsys):
    assert main(["bench", "pbr", "--size", "32x24", "--spp", "1", "--repeats", "1", "--scenes", "glass_door"]) == 0
    out = capsys.readouterr().out
    rows = [line.split() for line in out.splitlines() if line.startswith(("rgb ", "frame "))]
    assert sorted({r[2] for r in rows}) == sorted(VARIANTS)
    assert all(float(r[5]) > 0 for r in rows)
    assert main(["bench", "pbr", "--spp", "0"]) == 2
