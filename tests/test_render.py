"""MuJoCo renderer: exact depth, projection, masks against ray casting, determinism."""

import mujoco
import numpy as np
import pytest

from sim.camera import CameraSpec, intrinsics, mj_pose_from_cv, cv_from_mj, pixel_rays
from sim.render import MujocoRenderer
from worlds.optics import CLASS_INDEX, GROUP_MIRROR, GROUP_TRANSPARENT

# Camera at the origin, 1 m up, looking along +y (OpenCV: x right = +x, y down = -z, z forward = +y).
LOOK_Y = np.eye(4)
LOOK_Y[:3, :3] = np.column_stack([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
LOOK_Y[:3, 3] = [0, 0, 1]


def tiny_world(mirror=False, tilt=False) -> mujoco.MjModel:
    """A floor, a red wall at y = 5, a glass pane at y = 3, a tilted opaque box, a mirror."""
    s = mujoco.MjSpec()
    s.nuser_geom = 1
    s.visual.global_.offwidth, s.visual.global_.offheight = 1280, 720
    w = s.worldbody
    box = mujoco.mjtGeom.mjGEOM_BOX
    w.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[10, 10, 0.1], rgba=[.5, .5, .5, 1], userdata=[0])
    w.add_geom(name="wall", type=box, size=[4, 0.1, 3], pos=[0, 5.1, 1], rgba=[.8, .3, .3, 1], userdata=[0])
    w.add_geom(name="pane", type=box, size=[0.8, 0.01, 0.6], pos=[0.3, 3.01, 1.1], rgba=[.6, .8, .9, .3],
               userdata=[CLASS_INDEX["transparent"]], group=GROUP_TRANSPARENT)
    w.add_geom(name="steel", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.15, 0.4], pos=[-1.2, 2.5, 0.4],
               rgba=[.7, .7, .75, 1], userdata=[CLASS_INDEX["specular"]])
    if tilt:
        w.add_geom(name="tilted", type=box, size=[0.4, 0.3, 0.3], pos=[1.3, 2.2, 0.6],
                   euler=[0.3, 0.5, 0.7], rgba=[.2, .6, .2, 1], userdata=[0])
    if mirror:
        w.add_geom(name="back", type=box, size=[4, 0.1, 3], pos=[0, -1.1, 1], rgba=[.3, .3, .8, 1], userdata=[0])
        # local +Z of the mirror box faces -y, toward the camera
        w.add_geom(name="mirror", type=box, size=[0.6, 0.6, 0.01], pos=[0, 2.01, 1], euler=[90, 0, 0],
                   rgba=[.9, .9, .9, 1], userdata=[CLASS_INDEX["mirror"]], group=GROUP_MIRROR)
    w.add_light(pos=[0, 0, 3], dir=[0, 0, -1], castshadow=False)
    w.add_camera(name="view", pos=[0, 0, 1])
    s.compiler.degree = True
    return s.compile()


def render(model, T=LOOK_Y, spec=CameraSpec(160, 120, 58.0)):
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    r = MujocoRenderer(model, spec)
    try:
        return r.render(data, T), data
    finally:
        r.close()


def cast(model, data, T, K, rows, cols):
    """Independent truth: mj_multiRay from the camera through pixel centres."""
    rays = pixel_rays(K, 1, 1)  # shape helper only
    u = (cols + 0.5 - K[0, 2]) / K[0, 0]
    v = (rows + 0.5 - K[1, 2]) / K[1, 1]
    d_cam = np.stack([u, v, np.ones_like(u)], 1)
    d_world = d_cam @ T[:3, :3].T
    norm = np.linalg.norm(d_world, axis=1)
    unit = d_world / norm[:, None]
    n = len(rows)
    geomid = np.empty(n, np.int32)
    dist = np.empty(n)
    mujoco.mj_multiRay(model, data, T[:3, 3].copy(), unit.reshape(-1), None, 1, -1, geomid, dist, None, n, 100.0)
    del rays
    return geomid, dist / norm  # z-depth


def test_plane_at_known_distance():
    frame, _ = render(tiny_world(), spec=CameraSpec(424, 240, 58.0))
    # The wall's front face is at y = 5.0; the glass pane covers the middle, so look at
    # depth_behind (first non-glass surface) on rows above the floor.
    wall = frame.depth_behind[:100]
    assert np.all(np.abs(wall[np.isfinite(wall)] - 5.0) < 1e-3)
    pane = frame.mask("transparent")
    assert pane.sum() > 1000
    assert np.all(np.abs(frame.depth[pane] - 3.0) < 1e-3)
    assert np.all(np.abs(frame.depth_behind[pane] - 5.0) < 1e-3)


def test_intrinsics_match_fovy():
    K = intrinsics(424, 240, 58.0)
    assert K[0, 2] == 212 and K[1, 2] == 120
    assert np.isclose(2 * np.degrees(np.arctan(120 / K[1, 1])), 58.0)
    assert 87.0 < CameraSpec(424, 240, 58.0).fovx_deg < 90.0


def test_pose_round_trip():
    T = LOOK_Y.copy()
    pos, quat = mj_pose_from_cv(T)
    xmat = np.empty(9)
    mujoco.mju_quat2Mat(xmat, quat)
    np.testing.assert_allclose(cv_from_mj(pos, xmat), T, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_world_points_project_to_their_pixels_with_exact_depth(seed):
    model = tiny_world(tilt=True)
    rng = np.random.default_rng(seed)
    T = LOOK_Y.copy()
    T[:3, 3] += rng.uniform(-0.3, 0.3, 3)
    frame, data = render(model, T)
    np.testing.assert_allclose(frame.T_world_cam, T, atol=1e-9)
    rows, cols = rng.integers(0, 120, 400), rng.integers(0, 160, 400)
    geomid, _ = cast(model, data, T, frame.K, rows, cols)
    hit = geomid >= 0
    # world hit points along the pixel-centre rays, found by ray casting
    u = (cols + 0.5 - frame.K[0, 2]) / frame.K[0, 0]
    v = (rows + 0.5 - frame.K[1, 2]) / frame.K[1, 1]
    _, zdepth = cast(model, data, T, frame.K, rows, cols)
    p_cam = np.stack([u, v, np.ones_like(u)], 1) * zdepth[:, None]
    p_world = p_cam @ T[:3, :3].T + T[:3, 3]
    # project them back with K and T_world_cam
    T_cam_world = np.linalg.inv(frame.T_world_cam)
    q = p_world[hit] @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    uv = q[:, :2] / q[:, 2:] * [frame.K[0, 0], frame.K[1, 1]] + frame.K[:2, 2]
    np.testing.assert_allclose(uv, np.stack([cols[hit] + 0.5, rows[hit] + 0.5], 1), atol=1e-6)
    interior = interior_pixels(frame.geom)[rows[hit], cols[hit]]
    err = np.abs(frame.depth[rows[hit], cols[hit]] - q[:, 2])[interior]
    assert interior.sum() > 200
    assert err.max() < 1e-3, err.max()


def interior_pixels(geom):
    """Pixels whose 3x3 neighbourhood shows one geom (edges may differ by rasterisation)."""
    pad = np.pad(geom, 1, mode="edge")
    same = np.ones_like(geom, bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            same &= pad[1 + dy:1 + dy + geom.shape[0], 1 + dx:1 + dx + geom.shape[1]] == geom
    return same


def test_masks_match_ray_casting():
    model = tiny_world(mirror=True, tilt=True)
    frame, data = render(model)
    classes = np.asarray(model.geom_user[:, 0], int)
    rows, cols = np.meshgrid(np.arange(0, 120, 3), np.arange(0, 160, 3), indexing="ij")
    rows, cols = rows.ravel(), cols.ravel()
    geomid, _ = cast(model, data, LOOK_Y, frame.K, rows, cols)
    interior = interior_pixels(frame.geom)[rows, cols]
    expected = np.where(geomid >= 0, classes[np.maximum(geomid, 0)], -1)
    got = frame.classes[rows, cols]
    assert interior.mean() > 0.8
    np.testing.assert_array_equal(got[interior], expected[interior])
    np.testing.assert_array_equal(frame.geom[rows, cols][interior], geomid[interior])
    for name in ("transparent", "mirror", "specular"):
        assert frame.mask(name).any(), name


def test_mirror_virtual_depth():
    frame, _ = render(tiny_world(mirror=True))
    mirror = frame.mask("mirror")
    assert mirror.any()
    # camera 2 m from the mirror, back wall 1 m behind the camera: virtual depth 2 + 3 = 5 m on axis
    r, c = 60, 80
    assert mirror[r, c]
    assert abs(frame.depth[r, c] - 2.0) < 1e-3
    assert abs(frame.depth_mirror[r, c] - 5.0) < 2e-3
    assert np.all(np.isnan(frame.depth_mirror[~mirror]))


def test_same_inputs_same_bytes():
    model = tiny_world(mirror=True, tilt=True)
    a, _ = render(model)
    b, _ = render(model)
    for name in ("rgb", "depth", "depth_behind", "depth_mirror", "geom", "classes"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name


def test_glass_is_visible_in_rgb():
    frame, _ = render(tiny_world())
    pane = frame.mask("transparent")
    wall_only = ~pane & np.isfinite(frame.depth) & (np.abs(frame.depth - 5.0) < 1e-2)
    # tinted, lit glass blends with the red wall: neither invisible nor opaque grey
    diff = np.abs(frame.rgb[pane].mean(0) - frame.rgb[wall_only].mean(0)).max()
    assert diff > 8


def test_size_beyond_buffer_is_rejected():
    model = tiny_world()
    with pytest.raises(ValueError, match="width"):
        CameraSpec(2000, 240)
    model.vis.global_.offwidth = 320
    with pytest.raises(ValueError, match="offscreen buffer"):
        MujocoRenderer(model, CameraSpec(424, 240))
