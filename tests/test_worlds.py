"""Tests for worlds/: every registered generator, the static map, glassware,
study-scene solvability and the helpers."""

from __future__ import annotations

import json
import math
from functools import lru_cache

import mujoco
import numpy as np
import pytest
from scipy.ndimage import distance_transform_edt, label

from worlds import STUDY_WORLDS, WORLDS, build_world, list_worlds
from worlds.check import check_world
from worlds.geometry import camera_from_pose2d, look_at
from worlds.glassware import PROFILES, make_glassware, signed_volume
from worlds.optics import CLASS_INDEX, geom_classes
from worlds.static_map import footprint_map, glass_map
from worlds.study_scenes import StudyConfig
from worlds.tabletop import TabletopConfig
from worlds.world import Pose2D

SEEDS = (0, 1, 7)
ROBOT_HALF_WIDTH = 0.2  # m, Go2 half width (0.155) plus margin


@lru_cache(maxsize=None)
def world(name: str, seed: int):
    return build_world(name, seed)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name", sorted(WORLDS))
def test_world_compiles_and_checks(name, seed):
    w = world(name, seed)
    check_world(w)
    assert w.name == name and w.seed == seed
    assert 0 < w.model.ngeom < 300
    assert len({CLASS_INDEX["transparent"]} & set(geom_classes(w.model).tolist())) == 1
    assert w.model.vis.global_.offwidth == 1280 and w.model.vis.global_.offheight == 720
    assert 1 <= w.model.nlight <= 3 and not w.model.light_castshadow.any()
    json.dumps(w.params)  # JSON-serialisable
    # the XML reloads with the same optical classes
    reloaded = mujoco.MjModel.from_xml_string(w.xml)
    np.testing.assert_array_equal(geom_classes(reloaded), geom_classes(w.model))


@pytest.mark.parametrize("name", sorted(WORLDS))
def test_same_seed_same_world_different_seed_differs(name):
    a, b, c = world(name, 1), build_world(name, 1), world(name, 7)
    assert a.xml == b.xml
    assert json.dumps(a.params, sort_keys=True) == json.dumps(b.params, sort_keys=True)
    np.testing.assert_array_equal(a.static_map.occupied, b.static_map.occupied)
    assert all(np.array_equal(u, v) for u, v in zip(a.views, b.views))
    assert a.xml != c.xml and a.params != c.params


def test_registry_errors_and_listing():
    assert [n for n, _ in list_worlds()] == list(WORLDS)
    assert all(desc and "\n" not in desc for _, desc in list_worlds())
    with pytest.raises(ValueError, match="glass_door"):
        build_world("nope", 0)
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match="seed"):
            build_world("glass_door", bad)


def test_configs_validate():
    with pytest.raises(ValueError, match="start_jitter"):
        StudyConfig(start_jitter=2.0)
    with pytest.raises(ValueError, match="cups"):
        TabletopConfig(cups=(5, 2))


@pytest.mark.parametrize("seed", SEEDS)
def test_tabletop_glassware_counts_and_spacing(seed):
    w = world("tabletop_glassware", seed)
    lay = w.params["layout"]
    items = lay["glassware"]
    kinds = [p["kind"] for p in items]
    assert 3 <= kinds.count("cup") <= 6 and 3 <= kinds.count("wine_glass") <= 6
    xy = np.array([[p["x"], p["y"]] for p in items])
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(len(xy)) * 9
    assert d.min() >= 0.12
    # the model holds exactly these transparent meshes, standing on the table
    trans = [g for g in range(w.model.ngeom) if geom_classes(w.model)[g] == CLASS_INDEX["transparent"]]
    assert sorted(w.model.geom(g).name for g in trans) == sorted(p["name"] for p in items)
    target = np.array([xy[:, 0].mean(), xy[:, 1].mean(), lay["table"]["top"] + 0.07])
    for T in w.views:
        dist = np.linalg.norm(T[:3, 3] - target)
        assert 0.3 - 1e-6 <= dist <= 1.3 + 1e-6
        assert T[2, 2] < 0  # looking down


@pytest.mark.parametrize("kind", sorted(PROFILES))
def test_glassware_is_closed_outward_solid(kind):
    verts, faces, dims = make_glassware(kind, np.random.default_rng(3))
    edges = {}
    for a, b, c in faces:
        for e in ((a, b), (b, c), (c, a)):
            edges[e] = edges.get(e, 0) + 1
    assert all(n == 1 and edges.get((e[1], e[0])) == 1 for e, n in edges.items())  # watertight, consistent
    outer = math.pi * dims["radius"] ** 2 * dims["height"]
    assert 0 < signed_volume(verts, faces) < outer  # outward winding, hollow (wall thickness)


TINY = """<mujoco><size nuser_geom="1"/><worldbody>
  <geom name="a/box" type="box" size="0.5 0.1 0.3" pos="1 1 0.3" euler="0 0 0.6" user="0"/>
  <geom name="a/tilted" type="box" size="0.4 0.05 0.2" pos="-1 0 0.3" euler="0.5 0.3 0.2" user="3"/>
  <geom name="a/cyl" type="cylinder" size="0.2 0.3" pos="0 -1 0.3" user="2"/>
  <geom name="a/high" type="box" size="0.3 0.3 0.05" pos="0 1 1.5" user="0"/>
  <geom name="a/glass" type="box" size="0.3 0.01 0.5" pos="0 0 0.5" user="1" rgba="1 1 1 0.2"/>
</worldbody></mujoco>"""


def test_static_map_rasterises_exactly_and_leaves_glass_out():
    model = mujoco.MjModel.from_xml_string(TINY)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    m = footprint_map(model, ("opaque", "mirror", "specular"), z_band=(0.03, 0.6))
    ny, nx = m.occupied.shape
    px, py = np.meshgrid(m.origin[0] + (np.arange(nx) + 0.5) * 0.05, m.origin[1] + (np.arange(ny) + 0.5) * 0.05)
    ref = np.zeros_like(m.occupied)
    for name in ("a/box", "a/tilted"):  # brute force: sample the band densely
        g = model.geom(name).id
        R, c, h = data.geom_xmat[g].reshape(3, 3), data.geom_xpos[g], model.geom_size[g]
        for z in np.linspace(0.03, 0.6, 400):
            q = (np.stack([px - c[0], py - c[1], np.full_like(px, z - c[2])], -1)) @ R
            ref |= np.all(np.abs(q) <= h + 1e-9, axis=-1)
    ref |= (px - 0) ** 2 + (py + 1) ** 2 <= 0.2 ** 2
    assert (m.occupied != ref).sum() <= 2  # dense z sampling may miss a grazing cell
    assert m.occupied.sum() > 100
    row, col = m.world_to_cell(0.0, 0.0)
    assert not m.occupied[row, col]  # the glass is left out
    assert glass_map(model, m).occupied[row, col]
    row, col = m.world_to_cell(0.0, 1.0)
    assert not m.occupied[row, col]  # above the band
    everything = footprint_map(model)  # default: every class, on the same grid
    assert everything.origin == m.origin
    np.testing.assert_array_equal(everything.occupied, m.occupied | glass_map(model, m).occupied)


@pytest.mark.parametrize("seed", SEEDS)
def test_glass_door_cells_free_frame_cells_occupied(seed):
    w = world("glass_door", seed)
    m = w.model
    for part, occupied in (("door0/pane", False), ("door0/frame_left", True), ("door0/frame_right", True)):
        x, y = m.geom(part).pos[:2]
        row, col = w.static_map.world_to_cell(x, y)
        assert w.static_map.occupied[row, col] == occupied, part
    row, col = w.static_map.world_to_cell(*m.geom("door0/pane").pos[:2])
    assert glass_map(m, w.static_map).occupied[row, col]


def _ray_hits_glass_first(w, z: float) -> bool:
    d = mujoco.MjData(w.model)
    mujoco.mj_kinematics(w.model, d)
    p = np.array([w.start.x, w.start.y, z])
    v = np.array([w.goal[0] - w.start.x, w.goal[1] - w.start.y, 0.0])
    length = np.linalg.norm(v)
    gid = np.zeros(1, np.int32)
    dist = mujoco.mj_ray(w.model, d, p, v / length, None, 1, -1, gid)
    return 0 <= dist < length and geom_classes(w.model)[gid[0]] == CLASS_INDEX["transparent"]


def _connected(occ: np.ndarray, res: float, inflate: float, a, b, smap) -> bool:
    free = distance_transform_edt(~occ) * res > inflate
    lab, _ = label(free)
    ra, ca = smap.world_to_cell(*a)
    rb, cb = smap.world_to_cell(*b)
    return lab[ra, ca] != 0 and lab[ra, ca] == lab[rb, cb]


@pytest.mark.parametrize("seed", SEEDS + (3, 11))
@pytest.mark.parametrize("name", STUDY_WORLDS)
def test_study_scene_glass_blocks_route_and_is_solvable(name, seed):
    w = world(name, seed)
    for z in (0.06, 0.2, 0.38):  # the whole robot band hits glass first on the straight line
        assert _ray_hits_glass_first(w, z), z
    smap = w.static_map
    with_glass = smap.occupied | glass_map(w.model, smap, (0.05, 0.40)).occupied
    start = (w.start.x, w.start.y)
    assert _connected(with_glass, smap.resolution, ROBOT_HALF_WIDTH, start, w.goal, smap)
    # every passage is >= 1.0 m: still connected when inflated by just under half of it
    assert _connected(with_glass, smap.resolution, 0.45, start, w.goal, smap)
    # the glass really is what blocks the straight line: the map alone shows it free
    n = 2000  # 3-5 mm steps: cannot skip a one-cell glass footprint
    xs, ys = np.linspace(start[0], w.goal[0], n), np.linspace(start[1], w.goal[1], n)
    rows, cols = smap.world_to_cell(xs, ys)
    assert not smap.occupied[rows, cols].any() and with_glass[rows, cols].any()


@pytest.mark.parametrize("name", STUDY_WORLDS)
def test_study_view0_is_robot_camera(name):
    w = world(name, 0)
    T = w.views[0]
    np.testing.assert_allclose(T[:3, 3], [w.start.x, w.start.y, 0.30])
    np.testing.assert_allclose(T[:3, 2], [math.cos(w.start.yaw), math.sin(w.start.yaw), 0.0], atol=1e-12)
    r = w.start_region
    assert r.xmin <= w.start.x <= r.xmax and r.ymin <= w.start.y <= r.ymax
    to_goal = math.atan2(w.goal[1] - w.start.y, w.goal[0] - w.start.x)
    assert abs(math.remainder(w.start.yaw - to_goal, 2 * math.pi)) < 0.2


@pytest.mark.parametrize("seed", SEEDS)
def test_indoor_views_and_content(seed):
    w = world("indoor_random", seed)
    assert len(w.views) >= 4
    assert all(0.3 <= T[2, 3] <= 1.6 for T in w.views)
    cls = geom_classes(w.model)
    names = [w.model.geom(g).name for g in range(w.model.ngeom)]
    assert any(n.startswith("door") and n.endswith("/pane") for n in names)
    assert (cls == CLASS_INDEX["specular"]).any()


def test_look_at_and_pose_camera():
    T = look_at((1.0, 2.0, 1.0), (3.0, 2.0, 0.0))
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], np.array([2.0, 0.0, -1.0]) / math.sqrt(5))
    assert T[2, 1] < 0  # image y (down) points down in the world
    T = camera_from_pose2d(Pose2D(0.5, -1.0, math.pi / 2), 0.3)
    np.testing.assert_allclose(T[:3, :3], [[1, 0, 0], [0, 0, 1], [0, -1, 0]], atol=1e-12)  # facing +y: right is +x
    np.testing.assert_allclose(T[:3, 3], [0.5, -1.0, 0.3])
    look_at((0, 0, 2), (0, 0, 0))  # straight down still gives a rigid pose
    with pytest.raises(ValueError):
        look_at((1, 1, 1), (1, 1, 1))


@pytest.mark.parametrize("seed", SEEDS)
def test_bare_obstacles_variant_is_the_same_room_without_glassware(seed):
    full, bare = world("glass_obstacles", seed), world("glass_obstacles_bare", seed)
    assert bare.name == "glass_obstacles_bare"
    furniture = [{k: o[k] for k in ("kind", "x", "y", "hx", "hy", "height")} for o in full.params["layout"]["obstacles"]]
    assert furniture == [{k: o[k] for k in ("kind", "x", "y", "hx", "hy", "height")}
                         for o in bare.params["layout"]["obstacles"]]
    assert np.allclose(full.start, bare.start) and np.allclose(full.goal, bare.goal)
    names = lambda w: {w.model.geom(g).name for g in range(w.model.ngeom)}  # noqa: E731
    dishes = {n for n in names(full) if "_on" in n or "_in" in n}
    assert dishes and not dishes & names(bare)
    assert names(bare) == names(full) - dishes
