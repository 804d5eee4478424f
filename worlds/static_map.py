"""Known static map: a 2D occupancy grid of the static geometry a robot of a given
height can hit, transparent geoms left out (as in the paper's robot study, where
glass is not pre-encoded in the global map).

A cell is occupied when its centre lies in the horizontal footprint of a geom's
slice inside the height band [z_min, z_max]. Boxes (and meshes, by their
oriented bounding box) are rasterised exactly for any orientation; vertical
cylinders exactly; tilted cylinders by sampling the band every 1 cm.
Geoms thinner than a cell (a 1 cm glass pane on a 5 cm grid) would fall between
cell centres, so every horizontal half-size is raised to at least
`resolution / sqrt(2)` before the test: thin walls always show as one or two cells.
"""

from __future__ import annotations

from typing import Iterable

import mujoco
import numpy as np

from worlds.optics import CLASS_INDEX, OPTICAL_CLASSES, geom_classes
from worlds.world import StaticMap

NON_TRANSPARENT = ("opaque", "mirror", "specular")


def _geom_boxes(model: mujoco.MjModel, data: mujoco.MjData, g: int):
    """(centre (3,), R (3,3), half (3,)) of a box-like geom, or None for other types."""
    R = data.geom_xmat[g].reshape(3, 3)
    t = model.geom_type[g]
    if t == mujoco.mjtGeom.mjGEOM_BOX:
        return data.geom_xpos[g].copy(), R, model.geom_size[g].copy()
    if t == mujoco.mjtGeom.mjGEOM_MESH:
        c_local, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        return data.geom_xpos[g] + R @ c_local, R, half.copy()
    return None


def _aabb(model, data, g) -> tuple[np.ndarray, np.ndarray]:
    """World axis-aligned bounding box (centre (3,), half-extent (3,)) of a geom."""
    R = data.geom_xmat[g].reshape(3, 3)
    box = _geom_boxes(model, data, g)
    if box is not None:
        c, R, half = box
        return c, np.abs(R) @ half
    r, h = model.geom_size[g, 0], model.geom_size[g, 1]
    if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER:
        axis = R[:, 2]
        return data.geom_xpos[g].copy(), np.abs(axis) * h + r * np.sqrt(np.maximum(0.0, 1 - axis ** 2))
    # sphere, capsule, ellipsoid: bounding sphere of the geom
    return data.geom_xpos[g].copy(), np.full(3, model.geom_rbound[g])


def _box_cells(px, py, c, R, half, z0, z1) -> np.ndarray:
    """Cells whose centre (px, py) has some z in [z0, z1] inside the oriented box."""
    lo, hi = np.full(px.shape, z0), np.full(px.shape, z1)
    for i in range(3):
        # local coordinate q_i(z) = a + z * r over the vertical line through the cell centre
        a = R[0, i] * (px - c[0]) + R[1, i] * (py - c[1]) - R[2, i] * c[2]
        r = R[2, i]
        if abs(r) < 1e-12:
            inside = np.abs(a) <= half[i]
            lo = np.where(inside, lo, np.inf)
            continue
        za, zb = (-half[i] - a) / r, (half[i] - a) / r
        lo, hi = np.maximum(lo, np.minimum(za, zb)), np.minimum(hi, np.maximum(za, zb))
    return lo <= hi


def _cylinder_cells(px, py, c, R, r, h, z0, z1) -> np.ndarray:
    axis = R[:, 2]
    if abs(axis[2]) > 1 - 1e-9:
        return (px - c[0]) ** 2 + (py - c[1]) ** 2 <= r * r
    occ = np.zeros(px.shape, bool)
    for z in np.arange(z0, z1 + 1e-9, 0.01):
        d = np.stack([px - c[0], py - c[1], np.full(px.shape, z - c[2])], axis=-1)
        along = d @ axis
        radial = np.linalg.norm(d - along[..., None] * axis, axis=-1)
        occ |= (np.abs(along) <= h) & (radial <= r)
    return occ


def footprint_map(model: mujoco.MjModel, classes: Iterable[str] = OPTICAL_CLASSES,
                  z_band: tuple[float, float] = (0.03, 0.60), resolution: float = 0.05,
                  margin: float = 0.5, bounds: tuple[float, float, float, float] | None = None) -> StaticMap:
    """Occupancy of the geoms of the given optical classes that reach into `z_band`.

    Args:
        model: compiled world (optical classes in geom user data).
        classes: optical class names to rasterise (default: all, glass included).
        z_band: (z_min, z_max) metres; geoms entirely outside are ignored.
        resolution: cell size (m).
        margin: extra border (m) around the bounding rectangle of all geoms.
        bounds: (xmin, xmax, ymin, ymax) to use instead of the geoms' extent.

    Returns:
        StaticMap with occupied (ny, nx) bool.
    """
    z0, z1 = z_band
    if not (z1 > z0 and resolution > 0 and margin >= 0):
        raise ValueError(f"footprint_map: need z_band max > min, resolution > 0, margin >= 0; "
                         f"got z_band={z_band}, resolution={resolution}, margin={margin}")
    wanted = {CLASS_INDEX[c] for c in classes}
    cls = geom_classes(model)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    planes = model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE
    boxes = [_aabb(model, data, g) if not planes[g] else None for g in range(model.ngeom)]
    if bounds is None:
        lo = np.min([c - e for c, e in filter(None, boxes)], axis=0)
        hi = np.max([c + e for c, e in filter(None, boxes)], axis=0)
        bounds = (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
    ox = np.floor((bounds[0] - margin) / resolution) * resolution
    oy = np.floor((bounds[2] - margin) / resolution) * resolution
    nx = int(np.ceil((bounds[1] + margin - ox) / resolution))
    ny = int(np.ceil((bounds[3] + margin - oy) / resolution))
    occ = np.zeros((ny, nx), bool)
    for g in range(model.ngeom):
        if planes[g] or int(cls[g]) not in wanted:
            continue
        ac, ae = boxes[g]
        if ac[2] + ae[2] < z0 or ac[2] - ae[2] > z1:
            continue
        c, rb = data.geom_xpos[g], model.geom_rbound[g]
        j0 = max(int(np.floor((ac[0] - ae[0] - ox) / resolution)) - 1, 0)
        j1 = min(int(np.floor((ac[0] + ae[0] - ox) / resolution)) + 2, nx)
        i0 = max(int(np.floor((ac[1] - ae[1] - oy) / resolution)) - 1, 0)
        i1 = min(int(np.floor((ac[1] + ae[1] - oy) / resolution)) + 2, ny)
        if j0 >= j1 or i0 >= i1:
            continue
        px, py = np.meshgrid(ox + (np.arange(j0, j1) + 0.5) * resolution,
                             oy + (np.arange(i0, i1) + 0.5) * resolution)
        box = _geom_boxes(model, data, g)
        min_half = resolution / np.sqrt(2.0)
        if box is not None:
            c_box, R, half = box
            horizontal = np.abs(R[2]) < 0.7  # local axes lying mostly in the floor plane
            half = np.where(horizontal, np.maximum(half, min_half), half)
            cells = _box_cells(px, py, c_box, R, half, z0, z1)
        elif model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER:
            R = data.geom_xmat[g].reshape(3, 3)
            cells = _cylinder_cells(px, py, c, R, max(model.geom_size[g, 0], min_half), model.geom_size[g, 1], z0, z1)
        else:  # spheres, capsules, ellipsoids: bounding disc
            cells = (px - c[0]) ** 2 + (py - c[1]) ** 2 <= rb * rb
        occ[i0:i1, j0:j1] |= cells
    return StaticMap(occupied=occ, origin=(float(ox), float(oy)), resolution=resolution)


def static_map(model: mujoco.MjModel, z_band: tuple[float, float] = (0.03, 0.60),
               resolution: float = 0.05, margin: float = 0.5) -> StaticMap:
    """The known static map: opaque, specular and mirror geoms in `z_band`, glass left out."""
    return footprint_map(model, NON_TRANSPARENT, z_band, resolution, margin)


def glass_map(model: mujoco.MjModel, like: StaticMap, z_band: tuple[float, float] = (0.03, 0.60)) -> StaticMap:
    """Footprint of the transparent geoms on the same grid as `like`."""
    ny, nx = like.occupied.shape
    ox, oy = like.origin
    res = like.resolution
    # bounds chosen so footprint_map reproduces exactly the grid of `like`
    bounds = (ox + 1e-9, ox + nx * res - 1e-9, oy + 1e-9, oy + ny * res - 1e-9)
    m = footprint_map(model, ("transparent",), z_band, res, 0.0, bounds)
    assert m.occupied.shape == like.occupied.shape and m.origin == like.origin
    return m
