"""Convert a compiled MuJoCo world and an OpenCV camera into a Mitsuba 3 scene dict.

`scene_dict(model, data, T_world_cam, K, width, height)` returns a `MitsubaScene`:
the dict for Mitsuba and `shape_geoms`, the MuJoCo geom id of every shape. Load
it with `load_scene(converted)`, i.e. `mi.load_dict(dict, optimize=False)`: the
default optimisation merges meshes that share a BSDF, which would break the one
shape per entry. Keys, in insertion order (kept by Mitsuba, so the k-th "geom"
key is `scene.shapes()[k]` and `shape_geoms[k]` its geom):

    "type": "scene"
    "integrator"      `path_integrator(max_depth)`: volpath (light passes thin glass)
    "sensor"          `sensor_dict(T_world_cam, K, width, height, spp=, seed=)`
    "environment"     dim constant emitter                  } the emitters, all left
    "headlight"       point light at the camera            } out with `lights=False`
    "light<i>"        one emitter per active MuJoCo light   } (prefixes: EMITTER_KEYS)
    "geom<id>_<part>" shapes: "geom7_box", "geom3_cylinder", "geom3_cap0", "geom12_mesh"...

Editing it (as the active-stereo renderer does):
    * camera: `scene["sensor"] = sensor_dict(T, K, w, h, ...)`; more cameras under
      any key not starting with "geom", rendered with `mi.render(scene, sensor=...)`.
    * BSDFs: `scene_dict(..., bsdf_override={"opaque": {...}, "specular": {...}})`
      uses that BSDF for every geom of those optical classes; after the fact
      `set_bsdf(scene, key, bsdf)` works for dict and `mi.Mesh` shapes alike.
    * emitters: `lights=False`, or delete the keys starting with EMITTER_KEYS.
    * AOVs: `geoms_from_shape_index(scene, shape_geoms, index)` maps the AOV
      integrator's `shape_index` image to geom ids in scalar and JIT variants.

Shapes: box -> `cube` scaled by its half-sizes (a UV-mapped mesh when textured),
plane -> `rectangle` (size 0 = infinite -> MuJoCo's far clip), sphere -> `sphere`,
cylinder -> `cylinder` + two `disk` caps, capsule -> `cylinder` + two spheres,
ellipsoid -> a mesh (Mitsuba's sphere ignores non-uniform scale, with a warning),
mesh -> `mi.Mesh` from `model.mesh_vert/mesh_face` with MuJoCo's normals. Any
other type raises a ValueError naming the geom. Robot geoms (group 3) are left
out, as in the MuJoCo renderer.

Materials by optical class: transparent -> `dielectric` (IOR 1.5) for refracting
solids (spheres, cylinders, glassware meshes, thick boxes) or `thindielectric`
for sheets (planes, boxes thinner than THIN_RATIO of their next size: panes,
table tops); mirror -> `conductor`; specular -> `roughconductor`; opaque ->
`diffuse`, or `roughplastic` when the MuJoCo material is shiny. MuJoCo colours
are display (sRGB) values and are linearised; a 2D texture (the first face of a
cube texture) becomes a linear float bitmap (texture x rgba, `raw`) tiled by
texrepeat.

Lights (`light_dicts`): MuJoCo lights are unshadowed and unattenuated, Mitsuba's
physical. A light of diffuse level c gives the irradiance of MuJoCo's level c at
LIGHT_REFERENCE_M; under a roof, directional and point lights become wide
downward spots; outdoors a directional light is a sun.
"""

from __future__ import annotations

import functools
import glob
import math
import os
import subprocess
import sys
from typing import Mapping, NamedTuple

import mujoco
import numpy as np

from worlds.optics import CLASS_INDEX, GROUP_ROBOT, OPTICAL_CLASSES, geom_classes

MITSUBA_FROM_CV = np.diag([-1.0, -1.0, 1.0])  # Mitsuba camera: x left, y up, z forward
EMITTER_KEYS = ("environment", "headlight", "light")
LIGHT_REFERENCE_M = 2.0  # a MuJoCo light's level is matched at this distance
ENVIRONMENT_RADIANCE = 0.03  # dim constant emitter, so open scenes are never black
HEADLIGHT_GAIN = 0.5  # the path tracer adds indirect light MuJoCo lacks; half keeps exposure close to MuJoCo
CEILING_SPOT_DEG = 80.0  # cutoff of the downward spot standing in for a light under a roof
GLASS_IOR = 1.5
THIN_RATIO = 0.1  # a box whose smallest half-size is below this x the next one is a sheet
SHINY = 0.25  # opaque materials with specular and shininess >= this become roughplastic
_DEFAULT_RGBA = np.array([0.5, 0.5, 0.5, 1.0], np.float32)  # MuJoCo's geom rgba default
_ELLIPSOID_SEGMENTS = (64, 32)
_LLVM_VARIANT = "llvm_ad_rgb"
_SCALAR_VARIANT = "scalar_rgb"
_LLVM_CANDIDATES = ("/usr/lib/x86_64-linux-gnu/libLLVM-19.so", "/usr/lib/llvm-19/lib/libLLVM.so",
                    "/usr/lib/x86_64-linux-gnu/libLLVM.so.19*", "/usr/lib/llvm-19/lib/libLLVM-19.so*")
PBR_HINT = "install the physically based rendering extra: pip install -e '.[pbr]'"


class MitsubaScene(NamedTuple):
    """A converted world: `scene` for `mi.load_dict`, `shape_geoms[k]` the geom id
    (int32) of the k-th shape of the loaded scene."""

    scene: dict
    shape_geoms: np.ndarray


# -- Mitsuba import and variant ---------------------------------------------------

def import_mitsuba():
    """The `mitsuba` module (no variant set); ImportError naming the pip extra when missing."""
    try:
        import mitsuba as mi
    except ImportError as exc:
        raise ImportError(f"the Mitsuba renderer needs mitsuba and drjit ({exc}); {PBR_HINT}") from None
    return mi


def _llvm_library() -> str | None:
    """A libLLVM that drjit's LLVM backend runs with: the user's DRJIT_LIBLLVM_PATH, else LLVM 19."""
    user = os.environ.get("DRJIT_LIBLLVM_PATH")
    if user:
        return user
    for pattern in _LLVM_CANDIDATES:
        for path in sorted(glob.glob(pattern)):
            if os.path.isfile(path):
                return path
    return None


_PROBE = """
import mitsuba as mi, numpy as np
mi.set_variant("llvm_ad_rgb")
s = mi.load_dict({"type": "scene", "integrator": {"type": "path"},
                  "sensor": {"type": "perspective", "film": {"type": "hdrfilm", "width": 8, "height": 8}},
                  "ball": {"type": "sphere", "center": [0, 0, 4], "bsdf": {"type": "dielectric"}},
                  "sky": {"type": "constant"}})
assert np.isfinite(np.array(mi.render(s, spp=4))).all()
print("ok")
"""


@functools.cache
def choose_variant() -> str:
    """`llvm_ad_rgb` when it runs here, else `scalar_rgb`; probed once per process.

    The system LLVM 14/15 makes drjit abort the whole process, so the LLVM variant
    is tried in a subprocess with DRJIT_LIBLLVM_PATH set to a found libLLVM-19 (or
    the user's setting); on success this process gets the same setting.
    """
    import_mitsuba()
    lib = _llvm_library()
    if lib is None:
        return _SCALAR_VARIANT
    env = dict(os.environ, DRJIT_LIBLLVM_PATH=lib)
    try:
        probe = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                               timeout=300)
    except (OSError, subprocess.TimeoutExpired):
        return _SCALAR_VARIANT
    if probe.returncode != 0 or "ok" not in probe.stdout:
        return _SCALAR_VARIANT
    os.environ.setdefault("DRJIT_LIBLLVM_PATH", lib)
    return _LLVM_VARIANT


def load_mitsuba(variant: str | None = None):
    """Import mitsuba and make `variant` current (None: keep a current one, else
    `choose_variant()`). Returns the `mitsuba` module.

    Raises:
        ImportError: mitsuba is not installed (names the pip extra).
        ValueError: the variant is not one this mitsuba build offers.
    """
    mi = import_mitsuba()
    if variant is None:
        variant = mi.variant() or choose_variant()
    if variant not in mi.variants():
        raise ValueError(f"mitsuba variant {variant!r} not available; expected one of {mi.variants()}")
    if variant == _LLVM_VARIANT and choose_variant() != _LLVM_VARIANT:
        raise ValueError(f"mitsuba variant {variant!r} does not run here (needs libLLVM 19, e.g. Debian's "
                         "libllvm19, or DRJIT_LIBLLVM_PATH); use 'scalar_rgb'")
    if mi.variant() != variant:
        mi.set_variant(variant)
    return mi


# -- camera ---------------------------------------------------------------------

def mitsuba_camera_to_world(T_world_cam: np.ndarray) -> np.ndarray:
    """4x4 `to_world` of a Mitsuba camera from an OpenCV T_world_cam (flip of x and y)."""
    T = np.array(T_world_cam, dtype=np.float64)
    T[:3, :3] = T[:3, :3] @ MITSUBA_FROM_CV
    return T


def sensor_dict(T_world_cam: np.ndarray, K: np.ndarray, width: int, height: int, *, spp: int = 16,
                seed: int = 0, pixel_centres: bool = False, near_clip: float = 1e-4,
                far_clip: float = 1e4) -> dict:
    """A `perspective` sensor with exactly OpenCV intrinsics K and pose T_world_cam.

    Args:
        K: 3x3, square pixels (fx == fy); any principal point. Pixel centres are at
            integer + 0.5, as in K's convention.
        spp: samples per pixel of the `independent` sampler (seeded by `seed`).
        pixel_centres: one sample exactly at every pixel centre (`stratified`
            without jitter) - for AOV passes, so depth and shape index are never
            averaged across edges.
        near_clip: metres; the AOV `dd.y` depth is measured from this plane.

    Raises:
        ValueError: non-square pixels.
    """
    mi = load_mitsuba()
    K = np.asarray(K, dtype=np.float64)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if not math.isclose(fx, fy, rel_tol=1e-9):
        raise ValueError(f"Mitsuba's perspective camera has square pixels; got fx={fx}, fy={fy}")
    sampler = ({"type": "stratified", "sample_count": 1, "jitter": False} if pixel_centres
               else {"type": "independent", "sample_count": int(spp), "seed": int(seed)})
    return {
        "type": "perspective",
        "fov": math.degrees(2.0 * math.atan(width / (2.0 * fx))),
        "fov_axis": "x",
        # measured: Mitsuba's offsets are fractions of the film, with the sign opposite to cx - W/2
        "principal_point_offset_x": (width / 2.0 - cx) / width,
        "principal_point_offset_y": (height / 2.0 - cy) / height,
        "near_clip": near_clip,
        "far_clip": far_clip,
        "to_world": mi.ScalarTransform4f(mitsuba_camera_to_world(T_world_cam).tolist()),
        "film": {"type": "hdrfilm", "width": int(width), "height": int(height), "rfilter": {"type": "box"},
                 "pixel_format": "rgb", "sample_border": False},
        "sampler": sampler,
    }


def path_integrator(max_depth: int = 16) -> dict:
    """Volumetric path tracer (no media here): unlike `path`, its light sampling passes
    through `thindielectric` sheets, so rooms behind glass panes are lit. Emitters
    are hidden so empty pixels are black, as in MuJoCo."""
    return {"type": "volpath", "max_depth": int(max_depth), "hide_emitters": True}


def aov_integrator() -> dict:
    """First-hit AOVs, glass included: ray length from the near plane, shape index."""
    return {"type": "aov", "aovs": "dd.y:depth,si:shape_index"}


# -- colours and materials --------------------------------------------------------

def srgb_to_linear(c) -> np.ndarray:
    """sRGB-encoded values in [0, 1] -> linear."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c) -> np.ndarray:
    """Linear values -> sRGB-encoded in [0, 1] (clipped)."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1.0 / 2.4) - 0.055)


def _rgb(value) -> dict:
    return {"type": "rgb", "value": [float(v) for v in value]}


def geom_rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
    """Display rgba of a geom: its own rgba unless it is MuJoCo's default, then its material's."""
    rgba = np.asarray(model.geom_rgba[g], np.float32)
    mat = model.geom_matid[g]
    if mat >= 0 and np.array_equal(rgba, _DEFAULT_RGBA):
        rgba = np.asarray(model.mat_rgba[mat], np.float32)
    return rgba


def _texture_id(model: mujoco.MjModel, g: int) -> int:
    mat = model.geom_matid[g]
    if mat < 0:
        return -1
    tex = int(model.mat_texid[mat, mujoco.mjtTextureRole.mjTEXROLE_RGB])
    if tex >= 0 and model.tex_type[tex] == mujoco.mjtTexture.mjTEXTURE_SKYBOX:
        return -1
    return tex


def texture_image(model: mujoco.MjModel, tex: int) -> np.ndarray:
    """(H, W, 3) float display colours in [0, 1] of a 2D texture (the first face of a cube one)."""
    w, h, nc = int(model.tex_width[tex]), int(model.tex_height[tex]), int(model.tex_nchannel[tex])
    data = model.tex_data[model.tex_adr[tex]:model.tex_adr[tex] + w * h * nc].reshape(h, w, nc)
    if model.tex_type[tex] == mujoco.mjtTexture.mjTEXTURE_CUBE and h >= 6 * w:
        data = data[:w]
    data = data[..., :3] if nc >= 3 else np.repeat(data[..., :1], 3, axis=2)
    return data.astype(np.float32) / 255.0


class _Albedo:
    """Linear albedo of one geom: a constant rgb, or a bitmap texture with a UV scale."""

    def __init__(self, model: mujoco.MjModel, g: int, cache: dict):
        self.rgba = geom_rgba(model, g)
        self.tex = _texture_id(model, g)
        mat = model.geom_matid[g]
        self.repeat = np.asarray(model.mat_texrepeat[mat], float) if mat >= 0 else np.ones(2)
        self.uniform = bool(model.mat_texuniform[mat]) if mat >= 0 else False
        self._model, self._cache = model, cache

    @property
    def textured(self) -> bool:
        return self.tex >= 0

    def texture(self, uv_scale=(1.0, 1.0)) -> dict:
        """Albedo as a Mitsuba texture dict (`rgb` or `bitmap`, `uv_scale` x texrepeat)."""
        if not self.textured:
            return _rgb(srgb_to_linear(self.rgba[:3]))
        mi = import_mitsuba()
        key = (self.tex, tuple(self.rgba[:3]))
        if key not in self._cache:
            image = srgb_to_linear(texture_image(self._model, self.tex) * self.rgba[:3])
            self._cache[key] = mi.Bitmap(np.ascontiguousarray(image, dtype=np.float32))
        scale = [float(self.repeat[0] * uv_scale[0]), float(self.repeat[1] * uv_scale[1])]
        return {"type": "bitmap", "bitmap": self._cache[key], "raw": True, "filter_type": "bilinear",
                "wrap_mode": "repeat", "to_uv": mi.ScalarTransform3f().scale(scale)}


def geom_bsdf(model: mujoco.MjModel, g: int, albedo: dict, sheet: bool = False) -> dict:
    """The Mitsuba BSDF of geom `g` by its optical class (see the module docstring).

    Args:
        albedo: the geom's linear albedo texture dict (`rgb` or `bitmap`).
        sheet: the shape is thin glass (`thindielectric`: no displacement, and the
            `volpath` integrator lets light through it), else a refracting solid.
    """
    cls = OPTICAL_CLASSES[int(geom_classes(model)[g])]
    rgba = geom_rgba(model, g)
    mat = model.geom_matid[g]
    specular = float(model.mat_specular[mat]) if mat >= 0 else 0.5
    shininess = float(model.mat_shininess[mat]) if mat >= 0 else 0.5
    roughness = float(model.mat_roughness[mat]) if mat >= 0 else 0.5
    if cls == "transparent":
        # MuJoCo blends glass colour over the background with its alpha, so the colour
        # a pane passes is 1 - alpha (1 - rgb); it is met twice (front and back face)
        passed = 1.0 - float(rgba[3]) * (1.0 - srgb_to_linear(rgba[:3]))
        tint = _rgb(np.sqrt(passed))
        if not sheet:
            return {"type": "dielectric", "int_ior": GLASS_IOR, "ext_ior": 1.0, "specular_transmittance": tint}
        return {"type": "thindielectric", "int_ior": GLASS_IOR, "ext_ior": 1.0, "specular_transmittance": tint}
    if cls == "mirror":
        return {"type": "conductor", "material": "none", "specular_reflectance": albedo}
    if cls == "specular":
        return {"type": "roughconductor", "material": "none", "distribution": "ggx",
                "alpha": float(np.clip(roughness, 0.02, 1.0)), "specular_reflectance": albedo}
    if specular >= SHINY and shininess >= SHINY:
        return {"type": "roughplastic", "distribution": "ggx", "alpha": 0.05 + 0.45 * (1.0 - shininess),
                "diffuse_reflectance": albedo, "specular_reflectance": specular}
    return {"type": "diffuse", "reflectance": albedo}


def set_bsdf(scene: dict, key: str, bsdf: dict) -> None:
    """Replace the BSDF of shape `key` (a plugin dict or an `mi.Mesh`) in a scene dict."""
    shape = scene[key]
    if isinstance(shape, dict):
        shape["bsdf"] = bsdf
    else:
        shape.set_bsdf(import_mitsuba().load_dict(bsdf))


# -- shapes -------------------------------------------------------------------------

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


def _geom_shapes(model: mujoco.MjModel, data: mujoco.MjData, g: int, albedo: _Albedo,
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


def _mujoco_mesh(model: mujoco.MjModel, g: int, T: np.ndarray, albedo: _Albedo, bsdf_for):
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


# -- lights -------------------------------------------------------------------------

def _look_at(origin: np.ndarray, direction: np.ndarray):
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    up = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    mi = import_mitsuba()
    return mi.ScalarTransform4f().look_at(origin=origin.tolist(), target=(origin + d).tolist(), up=up.tolist())


def _under_roof(model: mujoco.MjModel, data: mujoco.MjData, pos: np.ndarray) -> bool:
    """True when a geom (a ceiling) is straight above `pos`."""
    groups = np.ones(6, np.uint8)
    groups[GROUP_ROBOT] = 0
    gid = np.empty(1, np.int32)
    return mujoco.mj_ray(model, data, np.asarray(pos, float), np.array([0.0, 0.0, 1.0]), groups, 1, -1, gid) >= 0


def _view_distance(model: mujoco.MjModel, data: mujoco.MjData, T_world_cam: np.ndarray) -> float:
    """Median distance (m) to what a 7x5 fan of rays around the optical axis hits, in 0.3..10."""
    T = np.asarray(T_world_cam, float)
    u, v = np.meshgrid(np.linspace(-0.5, 0.5, 7), np.linspace(-0.3, 0.3, 5))
    dirs = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], 1) @ T[:3, :3].T
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    groups = np.ones(6, np.uint8)
    groups[GROUP_ROBOT] = 0
    gid = np.empty(len(dirs), np.int32)
    dist = np.empty(len(dirs))
    mujoco.mj_multiRay(model, data, T[:3, 3].copy(), dirs.ravel(), groups, 1, -1, gid, dist, None, len(dirs), 1e3)
    hits = dist[gid >= 0]
    return float(np.clip(np.median(hits), 0.3, 10.0)) if hits.size else LIGHT_REFERENCE_M


def _spot(pos: np.ndarray, direction: np.ndarray, cutoff_deg: float, intensity) -> dict:
    return {"type": "spot", "to_world": _look_at(pos, direction), "cutoff_angle": cutoff_deg,
            "beam_width": 0.75 * cutoff_deg, "intensity": _rgb(intensity)}


def light_dicts(model: mujoco.MjModel, data: mujoco.MjData, T_world_cam: np.ndarray) -> dict[str, dict]:
    """Emitters for the MuJoCo lights, the headlight and a dim environment.

    Point and spot lights become `point` and `spot` emitters whose irradiance at
    `LIGHT_REFERENCE_M` equals pi x the MuJoCo diffuse level (MuJoCo's shading at
    normal incidence). The headlight (ambient + diffuse) is a point light at the
    camera matched at the view's median distance. Under a roof, directional and point lights become a wide
    downward spot (`CEILING_SPOT_DEG`) instead: a Mitsuba sun would be blocked by
    the ceiling, and an omnidirectional light just under a ceiling paints a hot
    spot on it that turns every indirect bounce into a firefly. Outdoors a
    directional light is a `directional` sun with irradiance pi x level.
    """
    point_scale = math.pi * LIGHT_REFERENCE_M ** 2
    out: dict[str, dict] = {"environment": {"type": "constant", "radiance": _rgb([ENVIRONMENT_RADIANCE] * 3)}}
    head = model.vis.headlight
    if head.active:
        # matched at the view's typical distance, so close-up views are not blown out
        level = HEADLIGHT_GAIN * (np.asarray(head.diffuse) + np.asarray(head.ambient))
        reach = _view_distance(model, data, T_world_cam)
        out["headlight"] = {"type": "point", "position": np.asarray(T_world_cam)[:3, 3].tolist(),
                            "intensity": _rgb(level * math.pi * reach ** 2)}
    L = mujoco.mjtLightType
    for i in range(model.nlight):
        if not model.light_active[i]:
            continue
        pos, direction = np.array(data.light_xpos[i]), np.array(data.light_xdir[i])
        level = np.asarray(model.light_diffuse[i], float)
        kind = int(model.light_type[i])
        if kind == L.mjLIGHT_SPOT:
            cutoff = float(np.clip(model.light_cutoff[i], 1.0, 89.0))
            out[f"light{i}"] = _spot(pos, direction, cutoff, level * point_scale)
        elif kind in (L.mjLIGHT_POINT, L.mjLIGHT_DIRECTIONAL) and _under_roof(model, data, pos):
            out[f"light{i}"] = _spot(pos, direction, CEILING_SPOT_DEG, level * point_scale)
        elif kind == L.mjLIGHT_POINT:
            out[f"light{i}"] = {"type": "point", "position": pos.tolist(), "intensity": _rgb(level * point_scale)}
        elif kind == L.mjLIGHT_DIRECTIONAL:
            d = direction / np.linalg.norm(direction)
            out[f"light{i}"] = {"type": "directional", "direction": d.tolist(), "irradiance": _rgb(level * math.pi)}
        # image lights (mjLIGHT_IMAGE) have no counterpart here and are skipped
    return out


# -- the scene ------------------------------------------------------------------------

def scene_dict(model: mujoco.MjModel, data: mujoco.MjData, T_world_cam: np.ndarray, K: np.ndarray,
               width: int, height: int, *, spp: int = 16, seed: int = 0, max_depth: int = 16,
               lights: bool = True, bsdf_override: Mapping[str, dict] | None = None) -> MitsubaScene:
    """The Mitsuba scene of a MuJoCo world seen from an OpenCV camera.

    Args:
        model, data: the compiled world; geom poses come from `data.geom_xpos/xmat`
            (run `mj_forward` or `mj_kinematics` first).
        T_world_cam: (4, 4) camera-to-world, OpenCV axes.
        K: (3, 3) intrinsics in pixels (square pixels); width, height: pixels.
        spp, seed: samples per pixel and seed of the RGB sensor.
        max_depth: path length limit of the path tracer.
        lights: add the emitters (MuJoCo lights, headlight, dim environment).
        bsdf_override: optical class name -> BSDF dict used for every geom of
            that class instead of its material (e.g. grey diffuse for "opaque").

    Returns:
        MitsubaScene(scene dict, shape_geoms).

    Raises:
        ValueError: a geom type the converter cannot express (names the geom), an
            unknown class in `bsdf_override`, or non-square pixels.
        ImportError: mitsuba is missing (names the pip extra).
    """
    load_mitsuba()
    overrides = dict(bsdf_override or {})
    unknown = set(overrides) - set(CLASS_INDEX)
    if unknown:
        raise ValueError(f"bsdf_override classes {sorted(unknown)} unknown; expected some of {OPTICAL_CLASSES}")
    classes = geom_classes(model)
    scene: dict = {"type": "scene", "integrator": path_integrator(max_depth),
                   "sensor": sensor_dict(T_world_cam, K, width, height, spp=spp, seed=seed)}
    if lights:
        scene.update(light_dicts(model, data, T_world_cam))
    shape_geoms: list[int] = []
    bitmaps: dict = {}
    for g in range(model.ngeom):
        if model.geom_group[g] == GROUP_ROBOT:
            continue
        cls = OPTICAL_CLASSES[int(classes[g])]
        if cls in overrides:
            def bsdf_for(albedo, sheet, _b=overrides[cls]):
                return dict(_b)
        else:
            def bsdf_for(albedo, sheet, _g=g):
                return geom_bsdf(model, _g, albedo, sheet)
        for part, shape in _geom_shapes(model, data, g, _Albedo(model, g, bitmaps), bsdf_for):
            scene[f"geom{g}_{part}"] = shape
            shape_geoms.append(g)
    return MitsubaScene(scene, np.asarray(shape_geoms, np.int32))


def load_scene(converted: MitsubaScene):
    """`mi.load_dict` of a converted scene without the parser's optimisations: they
    merge shapes that share a BSDF, which would break `shape_geoms`' one shape per entry."""
    mi = load_mitsuba()
    scene = mi.load_dict(converted.scene, optimize=False)
    if len(scene.shapes()) != len(converted.shape_geoms):
        raise AssertionError(f"scene has {len(scene.shapes())} shapes, {len(converted.shape_geoms)} were converted")
    return scene


def geoms_from_shape_index(scene, shape_geoms: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Geom id per pixel from the AOV `shape_index` image of a loaded scene, -1 where nothing was hit.

    Scalar variants report 1 + the position in `scene.shapes()`; JIT (llvm/cuda)
    variants report the shape's registry id, which keeps growing across scenes in a
    process. Both are mapped here.
    """
    import drjit as dr

    mi = import_mitsuba()
    shapes = scene.shapes()
    if len(shapes) != len(shape_geoms):
        raise AssertionError(f"scene has {len(shapes)} shapes but {len(shape_geoms)} were converted")
    if mi.variant().startswith("scalar"):
        ids = np.arange(1, len(shapes) + 1)
    else:
        ids = np.array([int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(s))[0]) for s in shapes], np.int64)
    index = np.rint(np.asarray(index)).astype(np.int64)
    lut = np.full(int(max(ids.max(initial=0), index.max(initial=0))) + 1, -1, np.int32)
    lut[ids] = shape_geoms
    return lut[np.clip(index, 0, len(lut) - 1)]
