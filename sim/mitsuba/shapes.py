"""MuJoCo geoms as Mitsuba 3 shapes.

`geom_shapes(model, data, g, albedo, bsdf_for)` gives the (part, shape) pairs of
one geom, posed from `data.geom_xpos/xmat`: box -> `cube` scaled by its half-sizes
(a UV-mapped mesh when textured), plane -> `rectangle` (size 0 = infinite ->
MuJoCo's far clip), sphere -> `sphere`, cylinder -> `cylinder` + two `disk` caps,
capsule -> `cylinder` + two spheres, ellipsoid -> a mesh (Mitsuba's sphere ignores
non-uniform scale, with a warning), mesh -> `mi.Mesh` from
`model.mesh_vert/mesh_face` with MuJoCo's normals. Any other type raises a
ValueError naming the geom. A box whose smallest half-size is below THIN_RATIO x
the next one is a sheet (thin glass, see `sim.mitsuba.materials.geom_bsdf`).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from sim.mitsuba.materials import Albedo
from sim.mitsuba.variant import import_mitsuba, load_mitsuba

THIN_RATIO = 0.1  # a box whose smallest half-size is below this x the next one is a sheet
_ELLIPSOID_SEGMENTS = (64, 32)


def _pose(data: mujoco.MjData, g: int) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = data.geom_xmat[g].reshape(3, 3)
    T[:3, 3] = data.geom_xpos[g]
    return T


def _scale(*s: float) -> np.ndarray:
    return np.diag([*s, 1.0])


def _translate(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [x, y, z]
    return T


_FLIP_Z = np.diag([1.0, -1.0, -1.0, 1.0])  # 180 degrees about x: a disk facing -z


def _transform(T: np.ndarray):
    return import_mitsuba().ScalarTransform4f(np.asarray(T, dtype=np.float64).tolist())


def mesh_shape(name: str, verts: np.ndarray, faces: np.ndarray, bsdf: dict, normals: np.ndarray | None = None,
               uvs: np.ndarray | None = None):
    """An `mi.Mesh` from world-space (V, 3) vertices, (F, 3) faces and optional
    per-vertex normals and UVs, with `bsdf` (a dict) attached."""
    mi = load_mitsuba()
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf)
    mesh = mi.Mesh(name, len(verts), len(faces), props, has_vertex_normals=normals is not None,
                   has_vertex_texcoords=uvs is not None)
    params = mi.traverse(mesh)
    params["vertex_positions"] = np.ascontiguousarray(verts, np.float32).ravel()
    params["faces"] = np.ascontiguousarray(faces, np.uint32).ravel()
    if normals is not None:
        params["vertex_normals"] = np.ascontiguousarray(normals, np.float32).ravel()
    if uvs is not None:
        params["vertex_texcoords"] = np.ascontiguousarray(uvs, np.float32).ravel()
    params.update()
    return mesh


def _apply(T: np.ndarray, points: np.ndarray, normals: np.ndarray | None = None):
    p = points @ T[:3, :3].T + T[:3, 3]
    if normals is None:
        return p
    return p, normals @ T[:3, :3].T  # rigid pose: rotation maps normals


def box_mesh(half: np.ndarray, uniform: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Local box with flat normals and per-face UVs: metres (uniform) or 0..1 per face."""
    verts, normals, uvs, faces = [], [], [], []
    for axis in range(3):
        a, b = [k for k in range(3) if k != axis]
        for sign in (-1.0, 1.0):
            if sign < 0:
                a, b = b, a  # keep the winding outward on the negative face
            corners = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
            base = len(verts)
            for ca, cb in corners:
                p = np.zeros(3)
                p[axis], p[a], p[b] = sign * half[axis], ca * half[a], cb * half[b]
                verts.append(p)
                n = np.zeros(3)
                n[axis] = sign
                normals.append(n)
                uvs.append((p[a], p[b]) if uniform else ((ca + 1) / 2, (cb + 1) / 2))
            faces += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
    return np.array(verts), np.array(faces), np.array(normals), np.array(uvs)


def ellipsoid_mesh(radii: np.ndarray, n_seg: int = _ELLIPSOID_SEGMENTS[0],
                   n_stack: int = _ELLIPSOID_SEGMENTS[1]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local UV-sphere ellipsoid: (verts, faces, normals), outward winding."""
    theta = np.linspace(0.0, math.pi, n_stack + 1)
    phi = np.linspace(0.0, 2 * math.pi, n_seg + 1)[:-1]
    t, p = np.meshgrid(theta, phi, indexing="ij")
    unit = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    verts = unit * radii
    normals = unit / radii
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    faces = []
    for i in range(n_stack):
        for j in range(n_seg):
            a, b = i * n_seg + j, i * n_seg + (j + 1) % n_seg
            c, d = a + n_seg, b + n_seg
            faces += [(a, c, d), (a, d, b)]
    faces = np.array(faces)
    # drop the zero-area triangles at the poles
    tri = verts[faces]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return verts, faces[area > 1e-12], normals



def geom_shapes(model: mujoco.MjModel, data: mujoco.MjData, g: int, albedo: Albedo,
                 bsdf_for) -> list[tuple[str, object]]:
    """(part, shape) pairs of one geom; `bsdf_for(albedo_dict, sheet)` gives its BSDF."""
    T = _pose(data, g)
    size = model.geom_size[g]
    gtype = int(model.geom_type[g])
    G = mujoco.mjtGeom
    tw = _transform
    if gtype == G.mjGEOM_BOX:
        half = np.sort(size)
        sheet = bool(half[0] < THIN_RATIO * half[1])
        if albedo.textured:
            verts, faces, normals, uvs = box_mesh(size, albedo.uniform)
            verts, normals = _apply(T, verts, normals)
            return [("box", mesh_shape(f"geom{g}_box", verts, faces, bsdf_for(albedo.texture(), sheet),
                                       normals, uvs))]
        return [("box", {"type": "cube", "to_world": tw(T @ _scale(*size)), "bsdf": bsdf_for(albedo.texture(), sheet)})]
    if gtype == G.mjGEOM_PLANE:
        far = model.vis.map.zfar * model.stat.extent
        sx, sy = (float(s) if s > 0 else far for s in size[:2])
        uv = (sx, sy) if albedo.uniform else (1.0, 1.0)  # matches MuJoCo's plane tiling (measured)
        return [("plane", {"type": "rectangle", "to_world": tw(T @ _scale(sx, sy, 1.0)),
                           "bsdf": bsdf_for(albedo.texture(uv), True)})]
    if gtype == G.mjGEOM_SPHERE:
        return [("sphere", {"type": "sphere", "to_world": tw(T @ _scale(*[size[0]] * 3)),
                            "bsdf": bsdf_for(albedo.texture(), False)})]
    if gtype in (G.mjGEOM_CYLINDER, G.mjGEOM_CAPSULE):
        r, h = float(size[0]), float(size[1])
        bsdf = bsdf_for(albedo.texture(), False)
        parts = [("cylinder", {"type": "cylinder", "to_world": tw(T @ _translate(0, 0, -h) @ _scale(r, r, 2 * h)),
                               "bsdf": bsdf})]
        if gtype == G.mjGEOM_CYLINDER:
            parts += [("cap0", {"type": "disk", "to_world": tw(T @ _translate(0, 0, -h) @ _FLIP_Z @ _scale(r, r, 1)),
                                "bsdf": bsdf}),
                      ("cap1", {"type": "disk", "to_world": tw(T @ _translate(0, 0, h) @ _scale(r, r, 1)),
                                "bsdf": bsdf})]
        else:
            parts += [(f"cap{k}", {"type": "sphere", "to_world": tw(T @ _translate(0, 0, z) @ _scale(r, r, r)),
                                   "bsdf": bsdf}) for k, z in enumerate((-h, h))]
        return parts
    if gtype == G.mjGEOM_ELLIPSOID:
        verts, faces, normals = ellipsoid_mesh(np.asarray(size, float))
        verts, normals = _apply(T, verts, normals)
        return [("ellipsoid", mesh_shape(f"geom{g}_ellipsoid", verts, faces, bsdf_for(albedo.texture(), False),
                                         normals))]
    if gtype == G.mjGEOM_MESH:
        return [("mesh", _mujoco_mesh(model, g, T, albedo, bsdf_for))]
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"#{g}"
    raise ValueError(f"geom {name!r} (id {g}) has type {G(gtype).name}, which the Mitsuba converter cannot "
                     "express; supported: box, plane, sphere, cylinder, capsule, ellipsoid, mesh")


def _mujoco_mesh(model: mujoco.MjModel, g: int, T: np.ndarray, albedo: Albedo, bsdf_for):
    m = model.geom_dataid[g]
    v0, nv = model.mesh_vertadr[m], model.mesh_vertnum[m]
    f0, nf = model.mesh_faceadr[m], model.mesh_facenum[m]
    n0 = model.mesh_normaladr[m]
    faces = model.mesh_face[f0:f0 + nf]
    # one vertex per face corner, so MuJoCo's per-corner normals (sharp rims) carry over
    verts = model.mesh_vert[v0:v0 + nv][faces].reshape(-1, 3).astype(np.float64)
    normals = model.mesh_normal[n0:n0 + model.mesh_normalnum[m]][model.mesh_facenormal[f0:f0 + nf]].reshape(-1, 3)
    uvs = None
    if albedo.textured and model.mesh_texcoordadr[m] >= 0:
        t0 = model.mesh_texcoordadr[m]
        coords = model.mesh_texcoord[t0:t0 + model.mesh_texcoordnum[m]]
        uvs = coords[model.mesh_facetexcoord[f0:f0 + nf]].reshape(-1, 2)
    verts, normals = _apply(T, verts, normals.astype(np.float64))
    corners = np.arange(3 * nf).reshape(nf, 3)
    return mesh_shape(f"geom{g}_mesh", verts, corners, bsdf_for(albedo.texture(), False), normals, uvs)
