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

Robot geoms (group 3) are left out, as in the MuJoCo renderer. The parts live in
`sim.mitsuba.variant` (import, variant choice), `sim.mitsuba.shapes` (geoms ->
shapes), `sim.mitsuba.materials` (BSDFs, textures, colours) and
`sim.mitsuba.lights` (emitters); their public names are re-exported here.
"""

from __future__ import annotations

import math
from typing import Mapping, NamedTuple

import mujoco
import numpy as np

from sim.mitsuba.lights import (CEILING_SPOT_DEG, EMITTER_KEYS, ENVIRONMENT_RADIANCE, HEADLIGHT_GAIN,
                                LIGHT_REFERENCE_M, light_dicts)
from sim.mitsuba.materials import (GLASS_IOR, SHINY, Albedo, geom_bsdf, geom_rgba, linear_to_srgb, set_bsdf,
                                   srgb_to_linear, texture_id, texture_image)
from sim.mitsuba.shapes import THIN_RATIO, box_mesh, ellipsoid_mesh, geom_shapes, mesh_shape
from sim.mitsuba.variant import PBR_HINT, choose_variant, import_mitsuba, load_mitsuba
from worlds.optics import CLASS_INDEX, GROUP_ROBOT, OPTICAL_CLASSES, geom_classes

__all__ = [  # this module's API, with the names re-exported from the part modules
    "MITSUBA_FROM_CV", "MitsubaScene", "aov_integrator", "geoms_from_shape_index", "load_scene",
    "mitsuba_camera_to_world", "path_integrator", "scene_dict", "sensor_dict",
    "CEILING_SPOT_DEG", "EMITTER_KEYS", "ENVIRONMENT_RADIANCE", "HEADLIGHT_GAIN", "LIGHT_REFERENCE_M", "light_dicts",
    "GLASS_IOR", "SHINY", "Albedo", "geom_bsdf", "geom_rgba", "linear_to_srgb", "set_bsdf", "srgb_to_linear",
    "texture_id", "texture_image",
    "THIN_RATIO", "box_mesh", "ellipsoid_mesh", "geom_shapes", "mesh_shape",
    "PBR_HINT", "choose_variant", "import_mitsuba", "load_mitsuba",
]

MITSUBA_FROM_CV = np.diag([-1.0, -1.0, 1.0])  # Mitsuba camera: x left, y up, z forward


class MitsubaScene(NamedTuple):
    """A converted world: `scene` for `mi.load_dict`, `shape_geoms[k]` the geom id
    (int32) of the k-th shape of the loaded scene."""

    scene: dict
    shape_geoms: np.ndarray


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
        for part, shape in geom_shapes(model, data, g, Albedo(model, g, bitmaps), bsdf_for):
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
