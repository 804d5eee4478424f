"""MuJoCo raster renderer: RGB, exact z-depth, depth behind glass, optical-class
masks and mirror virtual depth from two GL passes.

Pass 1 (colour) draws transparent geoms blended with depth writes off, so its
depth buffer holds the first *non-transparent* surface: what leaks through glass.
Pass 2 (segmentation) draws every geom opaque with a flat ID colour, so its
colour buffer gives the first surface's geom and its depth buffer the exact
first-surface depth. Mirror virtual depth comes from `mj_multiRay` on the few
mirror pixels only.

Shadows are off by default: on this machine's software GL a shadow-casting light
costs about one extra full pass per light (~10x at 4096 shadowsize), and neither
the depth sensor models nor the navigation study read shadows. Pass
`shadows=True` for figures.
"""

from __future__ import annotations

import importlib.util
import os

import mujoco
import numpy as np

from sim.camera import CameraSpec, cv_from_mj, mj_pose_from_cv, pixel_rays
from sim.frame import Frame
from worlds.optics import CLASS_INDEX, GROUP_ROBOT, geom_classes


def _preload_triton() -> None:
    # triton (installed with torch) bundles its own LLVM. Loaded after Mesa's llvmpipe
    # has loaded the system LLVM it segfaults; loaded first, both coexist. So when
    # it is installed, load it before the first GL context.
    if importlib.util.find_spec("triton") is not None:
        import triton  # noqa: F401


def _gl_context_class():
    # mujoco picks its GL backend when first imported; if that happened before
    # MUJOCO_GL was set (e.g. a user script imported mujoco first) it chose GLFW,
    # which needs a display. Headless EGL is what this package asks for.
    if os.environ.get("MUJOCO_GL", "egl").lower() == "egl":
        from mujoco.egl import GLContext

        return GLContext
    return mujoco.GLContext


_MIRROR = CLASS_INDEX["mirror"]
_TRANSPARENT = CLASS_INDEX["transparent"]
_RAY_EPS = 1e-4  # metres: start reflected rays just off the mirror surface
_MAX_MIRROR_RAYS = 2000  # per frame; more mirror pixels are filled from a sub-grid


class MujocoRenderer:
    """Renders `Frame`s of a compiled world from a camera.

    Args:
        model: a compiled world (geoms carry optical classes, see worlds.optics).
        camera: CameraSpec (resolution and fovy); defaults to the D435 preset.
        camera_name: the model camera to render from. `view` (every world has one)
            is moved to the pose given to `render`; a mounted camera (e.g. on the
            robot) is rendered where physics put it.
        shadows: draw shadows of shadow-casting lights (slow on software GL).

    Raises:
        ValueError: the size exceeds the model's offscreen buffer, or the camera
            does not exist.
    """

    def __init__(self, model: mujoco.MjModel, camera: CameraSpec | None = None,
                 camera_name: str = "view", shadows: bool = False):
        self.model = model
        self.spec = camera or CameraSpec()
        w, h = self.spec.width, self.spec.height
        buf = (model.vis.global_.offwidth, model.vis.global_.offheight)
        if w > buf[0] or h > buf[1]:
            raise ValueError(f"render size {w}x{h} exceeds the world's offscreen buffer {buf[0]}x{buf[1]}")
        self.cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera_name)
        if self.cam_id < 0:
            raise ValueError(f"camera {camera_name!r} not in the model")
        model.cam_fovy[self.cam_id] = self.spec.fovy_deg
        self.K = self.spec.K
        self._rays = pixel_rays(self.K, w, h)
        self._classes = geom_classes(model)
        self._near = model.vis.map.znear * model.stat.extent
        self._far = model.vis.map.zfar * model.stat.extent

        # Curved primitives are drawn tessellated; 64 slices keep the chord error of a
        # 0.15 m cylinder under 0.2 mm, so raster depth matches ray casting to 1 mm.
        q = model.vis.quality
        q.numslices, q.numstacks = max(q.numslices, 64), max(q.numstacks, 32)
        # No multisampling: a segmentation pixel must be one geom's ID (MSAA blends ID
        # colours at edges into other IDs) and depth the pixel-centre sample. It also
        # halves the cost of every pass on software GL.
        q.offsamples = 0
        _preload_triton()
        self._gl = _gl_context_class()(w, h)
        self._gl.make_current()
        self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_50)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._con.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(model, maxgeom=max(1000, 2 * model.ngeom))
        self._option = mujoco.MjvOption()
        self._option.geomgroup[:] = 1
        self._option.geomgroup[GROUP_ROBOT] = 0
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = self.cam_id
        self._rect = mujoco.MjrRect(0, 0, w, h)
        self._rgb = np.empty((h, w, 3), np.uint8)
        self._seg = np.empty((h, w, 3), np.uint8)
        self._zbuf = np.empty((h, w), np.float32)
        self._zbuf_colour = np.empty((h, w), np.float32)

    def close(self) -> None:
        if self._gl is not None:
            self._gl.make_current()
            self._con.free()
            self._gl.free()
            self._gl = None

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    def place_camera(self, data: mujoco.MjData, T_world_cam: np.ndarray) -> None:
        """Move the (world-body) render camera to an OpenCV pose and update data."""
        pos, quat = mj_pose_from_cv(T_world_cam)
        self.model.cam_pos[self.cam_id] = pos
        self.model.cam_quat[self.cam_id] = quat
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_camlight(self.model, data)

    def camera_pose(self, data: mujoco.MjData) -> np.ndarray:
        """Current OpenCV T_world_cam of the render camera."""
        return cv_from_mj(data.cam_xpos[self.cam_id], data.cam_xmat[self.cam_id])

    def render(self, data: mujoco.MjData, T_world_cam: np.ndarray | None = None) -> Frame:
        """Render one Frame; with `T_world_cam` the camera is first moved there."""
        if T_world_cam is not None:
            self.place_camera(data, T_world_cam)
        self._gl.make_current()
        mujoco.mjv_updateScene(self.model, data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        mujoco.mjr_render(self._rect, self._scene, self._con)
        mujoco.mjr_readPixels(self._rgb, self._zbuf_colour, self._rect, self._con)

        flags = self._scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        try:
            mujoco.mjr_render(self._rect, self._scene, self._con)
            mujoco.mjr_readPixels(self._seg, self._zbuf, self._rect, self._con)
        finally:
            flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = False
            flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = False

        # GL rows run bottom-up; every output is flipped once, here.
        rgb = np.ascontiguousarray(self._rgb[::-1])
        depth = self._linear_depth(self._zbuf[::-1])
        geom, classes = self._decode_segmentation(self._seg[::-1])
        # The colour pass writes no depth for glass, so its depth buffer holds the first
        # surface behind it. Elsewhere the exact depth is used (the colour pass may have
        # drawn a reflection into a mirror's depth).
        depth_behind = depth.copy()
        glass = classes == _TRANSPARENT
        if glass.any():
            behind = self._linear_depth(self._zbuf_colour[::-1][glass])
            depth_behind[glass] = np.maximum(behind, depth[glass])
        T = self.camera_pose(data)
        depth_mirror = self._mirror_depth(data, T, depth, geom, classes)
        return Frame(rgb=rgb, depth=depth, depth_behind=depth_behind, depth_mirror=depth_mirror,
                     geom=geom, classes=classes, K=self.K.copy(), T_world_cam=T)

    def render_rgb(self, data: mujoco.MjData) -> np.ndarray:
        """Just the colour pass (for videos and figures)."""
        self._gl.make_current()
        mujoco.mjv_updateScene(self.model, data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        mujoco.mjr_render(self._rect, self._scene, self._con)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._con)
        return np.flipud(self._rgb).copy()

    def _linear_depth(self, zbuf: np.ndarray) -> np.ndarray:
        """Reversed-Z depth buffer values (1 = near, 0 = far) -> metric z-depth, +inf at far."""
        n, f = self._near, self._far
        # reversed Z: buffer = n (f - z) / (z (f - n))  <=>  z = n f / (n + buffer (f - n))
        with np.errstate(divide="ignore"):
            depth = np.float32(n * f) / (np.float32(n) + zbuf * np.float32(f - n))
        depth[zbuf <= 0.0] = np.inf
        return depth

    def _decode_segmentation(self, seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """ID colours -> (geom id, optical class) per pixel, -1 where no geom."""
        ngeom = self._scene.ngeom
        if ngeom < 255:  # ids fit the red channel
            segid = seg[..., 0]
        else:
            s = seg.astype(np.int32)
            segid = np.minimum(s[..., 0] | (s[..., 1] << 8) | (s[..., 2] << 16), ngeom + 1)
        lut_geom = np.full(max(256, ngeom + 2), -1, np.int32)
        for g in self._scene.geoms[:ngeom]:
            if g.segid >= 0 and g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                lut_geom[g.segid + 1] = g.objid
        lut_class = np.where(lut_geom >= 0, self._classes[np.maximum(lut_geom, 0)], -1).astype(np.int8)
        return lut_geom[segid], lut_class[segid]

    def _mirror_depth(self, data, T, depth, geom, classes) -> np.ndarray:
        return mirror_virtual_depth(self.model, data, self._rays, T, depth, geom, classes)


def mirror_virtual_depth(model: mujoco.MjModel, data: mujoco.MjData, rays: np.ndarray, T: np.ndarray,
                         depth: np.ndarray, geom: np.ndarray, classes: np.ndarray) -> np.ndarray:
    """Virtual z-depth of mirror pixels (the Frame's `depth_mirror`), by MuJoCo ray casting.

    Args:
        rays: (H, W, 3) camera-frame pixel rays with z = 1 (`pixel_rays`).
        T: OpenCV T_world_cam; depth, geom, classes: the first-surface images.

    Returns:
        (H, W) float32: camera -> mirror -> first surface path length as z along the
        pixel ray; NaN off mirrors, +inf where the reflection hits nothing.
    """
    out = np.full(depth.shape, np.nan, np.float32)
    rows, cols = np.nonzero(classes == _MIRROR)
    if rows.size == 0:
        return out
    rays_cam = rays[rows, cols]  # z = 1
    z = depth[rows, cols].astype(np.float64)
    R, c = T[:3, :3], T[:3, 3]
    dirs = rays_cam @ R.T
    norm = np.linalg.norm(dirs, axis=1, keepdims=True)
    hit = c + dirs * z[:, None]
    unit = dirs / norm
    normal = data.geom_xmat[geom[rows, cols]].reshape(-1, 3, 3)[:, :, 2]  # +Z face reflects
    refl = unit - 2.0 * np.sum(unit * normal, axis=1, keepdims=True) * normal
    refl /= np.linalg.norm(refl, axis=1, keepdims=True)
    start = hit + _RAY_EPS * refl
    # mj_multiRay shares one origin; reflected rays start on the mirror, so
    # cast them one by one on a sub-grid and fill the rest from it.
    stride = max(1, int(np.ceil(np.sqrt(rows.size / _MAX_MIRROR_RAYS))))
    cast = (rows % stride == 0) & (cols % stride == 0)
    groups = np.ones(6, np.uint8)
    groups[GROUP_ROBOT] = 0
    gid = np.empty(1, np.int32)
    dist = np.full(rows.size, -1.0)
    for i in np.flatnonzero(cast):
        dist[i] = mujoco.mj_ray(model, data, start[i], refl[i], groups, 1, -1, gid)
    if stride > 1:
        grid = np.full(((depth.shape[0] + stride - 1) // stride, (depth.shape[1] + stride - 1) // stride), np.nan)
        grid[rows[cast] // stride, cols[cast] // stride] = dist[cast]
        dist = grid[rows // stride, cols // stride]
        dist = np.where(np.isnan(dist), -1.0, dist)
    path = z * norm[:, 0] + dist + _RAY_EPS
    virtual = np.where(dist >= 0, path / norm[:, 0], np.inf)
    out[rows, cols] = virtual
    return out
