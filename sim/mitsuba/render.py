"""Mitsuba 3 path-traced renderer: the same `Frame` as `MujocoRenderer`, with RGB
from a physically based path tracer (glass refracts, mirrors reflect).

Per frame the world is converted (`sim.mitsuba.scene.scene_dict`) and rendered in
two passes:

1. RGB: `spp` path-traced samples per pixel, tonemapped to sRGB uint8.
2. AOV: one sample exactly at every pixel centre (stratified without jitter, box
   filter) of the first-hit ray length and shape index, so depth and geom ids are
   never averaged across edges. Glass counts as a surface, as in `Frame.depth`.

`depth_behind` (first non-transparent surface) and `depth_mirror` (mirror virtual
depth) come from MuJoCo ray casting, exactly as the MuJoCo renderer defines them.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from sim.camera import CameraSpec, cv_from_mj, pixel_rays
from sim.frame import Frame
from sim.mitsuba.scene import (aov_integrator, geoms_from_shape_index, linear_to_srgb, load_mitsuba,
                               load_scene, scene_dict, sensor_dict)
from sim.render import mirror_virtual_depth
from worlds.optics import CLASS_INDEX, GROUP_ROBOT, GROUP_TRANSPARENT, geom_classes

MAX_SPP = 4096
_NEAR_CLIP = 1e-4  # metres; the AOV ray length is measured from this plane
_AOV_SENSOR = "sensor_aov"
_TRANSPARENT = CLASS_INDEX["transparent"]


def check_spp(spp: int) -> int:
    """`spp` as an int in 1..MAX_SPP; ValueError naming the value otherwise."""
    if isinstance(spp, bool) or not isinstance(spp, (int, np.integer)) or not 1 <= spp <= MAX_SPP:
        raise ValueError(f"spp={spp!r} out of range: expected an integer in 1..{MAX_SPP} (samples per pixel)")
    return int(spp)


class MitsubaRenderer:
    """Renders `Frame`s of a compiled world with Mitsuba 3.

    Args:
        model: a compiled world (geoms carry optical classes, see worlds.optics).
        camera: CameraSpec (resolution and fovy); defaults to the D435 preset.
        spp: path-traced samples per pixel of the RGB pass (1..4096).
        variant: a Mitsuba variant; None picks `llvm_ad_rgb` when it runs here,
            else `scalar_rgb` (`sim.mitsuba.scene.choose_variant`). A process has
            one current variant; `render` switches to this one.
        seed: sampler seed; the same seed gives bit-identical output in a variant.

    Raises:
        ImportError: mitsuba is not installed (names `pip install -e '.[pbr]'`).
        ValueError: bad spp or variant, or a geom the converter cannot express.
    """

    def __init__(self, model: mujoco.MjModel, camera: CameraSpec | None = None, spp: int = 16,
                 variant: str | None = None, seed: int = 0):
        self.spp = check_spp(spp)
        self._mi = load_mitsuba(variant)
        self.variant = self._mi.variant()
        self.model = model
        self.spec = camera or CameraSpec()
        self.seed = int(seed)
        self.K = self.spec.K
        self._rays = pixel_rays(self.K, self.spec.width, self.spec.height)
        self._ray_norm = np.linalg.norm(self._rays, axis=2)
        self._classes = geom_classes(model)
        self._view = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "view")
        self._aov = None

    def close(self) -> None:
        """Nothing to free (Mitsuba objects are garbage collected); kept for parity with MujocoRenderer."""
        self._aov = None

    def camera_pose(self, data: mujoco.MjData) -> np.ndarray:
        """OpenCV T_world_cam of the world's `view` camera."""
        if self._view < 0:
            raise ValueError("the model has no `view` camera; pass T_world_cam to render")
        return cv_from_mj(data.cam_xpos[self._view], data.cam_xmat[self._view])

    def render(self, data: mujoco.MjData, T_world_cam: np.ndarray | None = None) -> Frame:
        """Render one Frame from `T_world_cam` (OpenCV axes; None: the `view` camera)."""
        mi = load_mitsuba(self.variant)
        T = self.camera_pose(data) if T_world_cam is None else np.array(T_world_cam, dtype=np.float64)
        w, h = self.spec.width, self.spec.height
        converted = scene_dict(self.model, data, T, self.K, w, h, spp=self.spp, seed=self.seed)
        converted.scene[_AOV_SENSOR] = sensor_dict(T, self.K, w, h, pixel_centres=True, near_clip=_NEAR_CLIP)
        scene = load_scene(converted)
        sensors = {s.id(): s for s in scene.sensors()}
        if self._aov is None:
            self._aov = mi.load_dict(aov_integrator())

        image = np.asarray(mi.render(scene, sensor=sensors["sensor"], spp=self.spp, seed=self.seed))
        rgb = np.round(linear_to_srgb(image[..., :3]) * 255.0).astype(np.uint8)

        aov = np.asarray(mi.render(scene, sensor=sensors[_AOV_SENSOR], integrator=self._aov, spp=1))
        geom = geoms_from_shape_index(scene, converted.shape_geoms, aov[..., 1])
        hit = geom >= 0
        # dd.y runs from the near plane: planar z = near + length * (z component of the unit ray)
        depth = np.where(hit, _NEAR_CLIP + aov[..., 0] / self._ray_norm, np.inf).astype(np.float32)
        classes = np.where(hit, self._classes[np.maximum(geom, 0)], -1).astype(np.int8)

        depth_behind = self._depth_behind(data, T, depth, classes)
        depth_mirror = mirror_virtual_depth(self.model, data, self._rays, T, depth, geom, classes)
        return Frame(rgb=rgb, depth=depth, depth_behind=depth_behind, depth_mirror=depth_mirror,
                     geom=geom, classes=classes, K=self.K.copy(), T_world_cam=T)

    def _depth_behind(self, data, T, depth, classes) -> np.ndarray:
        """First non-transparent surface on glass pixels, by ray casting from the camera
        with the transparent group hidden (the MuJoCo renderer's colour-pass depth)."""
        out = depth.copy()
        rows, cols = np.nonzero(classes == _TRANSPARENT)
        if rows.size == 0:
            return out
        dirs = self._rays[rows, cols] @ T[:3, :3].T
        norm = np.linalg.norm(dirs, axis=1)
        unit = np.ascontiguousarray(dirs / norm[:, None])
        groups = np.ones(6, np.uint8)
        groups[GROUP_TRANSPARENT] = 0
        groups[GROUP_ROBOT] = 0
        gid = np.empty(rows.size, np.int32)
        dist = np.empty(rows.size)
        mujoco.mj_multiRay(self.model, data, T[:3, 3].copy(), unit.reshape(-1), groups, 1, -1, gid, dist,
                           None, rows.size, math.inf)
        behind = np.where(gid >= 0, dist / norm, np.inf)
        out[rows, cols] = np.maximum(behind, depth[rows, cols])
        return out
