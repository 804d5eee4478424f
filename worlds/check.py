"""`check_world`: validate the invariants every generated world promises
(like stable-baselines3's env checker). Raises ValueError naming the first problem."""

from __future__ import annotations

import math

import mujoco
import numpy as np
from scipy.ndimage import distance_transform_edt

from worlds.optics import CLASS_INDEX, GROUP_OF_CLASS, OPTICAL_CLASSES, geom_classes
from worlds.static_map import glass_map
from worlds.world import World

MIN_CLEARANCE = 0.6  # m, start/goal to any obstacle (study scenes)


def effective_rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
    """The rgba a geom is drawn with: its material's if it has one, else its own."""
    mat = model.geom_matid[g]
    return model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]


def clearance(world: World, xy: tuple[float, float]) -> float:
    """Distance (m, grid accuracy) from a floor point to the nearest cell occupied by
    any geom (glass included) in the robot band, on the static map's grid."""
    occ = world.static_map.occupied | glass_map(world.model, world.static_map).occupied
    dist = distance_transform_edt(~occ) * world.static_map.resolution
    row, col = world.static_map.world_to_cell(xy[0], xy[1])
    if not (0 <= row < occ.shape[0] and 0 <= col < occ.shape[1]):
        return 0.0
    return float(dist[row, col])


def check_world(world: World) -> None:
    """Check optical classes, names, transparency, the `view` camera, views and
    (for study scenes) that start and goal are free and clear.

    Raises:
        ValueError: describing the first violated invariant.
    """
    m = world.model
    cls = geom_classes(m)
    names = [m.geom(g).name for g in range(m.ngeom)]
    for g, name in enumerate(names):
        if "/" not in name:
            raise ValueError(f"{world.name}: geom {g} name {name!r} is not '<element>/<part>'")
        c = OPTICAL_CLASSES[cls[g]]
        if m.geom_group[g] != GROUP_OF_CLASS[c]:
            raise ValueError(f"{world.name}: geom {name!r} class {c} has group {m.geom_group[g]}, "
                             f"expected {GROUP_OF_CLASS[c]}")
        alpha = float(effective_rgba(m, g)[3])
        if c == "transparent" and not 0.0 < alpha < 0.995:
            raise ValueError(f"{world.name}: transparent geom {name!r} alpha {alpha} outside (0, 0.995)")
        if c != "transparent" and alpha < 0.995:
            raise ValueError(f"{world.name}: {c} geom {name!r} has alpha {alpha} < 0.995 (would be drawn as glass)")
        if m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0:
            raise ValueError(f"{world.name}: geom {name!r} does not collide")
        if c == "mirror" and m.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX:
            raise ValueError(f"{world.name}: mirror geom {name!r} must be a box (reflection on its +Z face)")
    if len(set(names)) != len(names):
        raise ValueError(f"{world.name}: duplicate geom names")
    if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "view") < 0:
        raise ValueError(f"{world.name}: no camera named 'view'")
    if not world.views:
        raise ValueError(f"{world.name}: no views")
    for k, T in enumerate(world.views):
        if T.shape != (4, 4) or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6) \
                or not math.isclose(np.linalg.det(T[:3, :3]), 1.0, abs_tol=1e-6):
            raise ValueError(f"{world.name}: views[{k}] is not a rigid 4x4 transform")
    if world.start is not None:
        for label, xy in (("start", world.start[:2]), ("goal", world.goal)):
            row, col = world.static_map.world_to_cell(xy[0], xy[1])
            if world.static_map.occupied[row, col]:
                raise ValueError(f"{world.name}: {label} {xy} is occupied in the static map")
            # grid distance may under-estimate by up to one cell diagonal
            if clearance(world, xy) < MIN_CLEARANCE - world.static_map.resolution * math.sqrt(2):
                raise ValueError(f"{world.name}: {label} {xy} is {clearance(world, xy):.2f} m from an obstacle, "
                                 f"need >= {MIN_CLEARANCE} m")
    n_transparent = int((cls == CLASS_INDEX["transparent"]).sum())
    if n_transparent == 0:
        raise ValueError(f"{world.name}: no transparent geoms")
