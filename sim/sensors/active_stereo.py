"""Physically based active stereo (`d435-pbr`, `d455-pbr`): render the IR pair of a
world with Mitsuba, match it with semi-global matching, return depth.

`ActiveStereoSensor(pbr_config("d435-pbr")).measure_scene(model, data, T_world_cam,
camera, rng)` gives what a RealSense-like camera at that pose would report:
(H, W) float32 planar z-depth in metres at the camera's resolution, aligned to
the left imager (= the frame's camera), 0.0 = no return, as `DepthSensor.measure`.

Per call:
1. the world's Mitsuba scene in IR (`sim.sensors.ir_render`): grey NIR albedos,
   glass and mirrors as dielectric / thin sheets / conductors, the seeded dot
   projector midway between the imagers, weak ambient IR; rendered by the
   `ir_direct` integrator (`sim.sensors.ir_integrator`: specular chains, then the
   projector's direct light with shadow rays through glass), which needs a JIT
   Mitsuba variant (llvm_ad_rgb);
2. left imager at the pose, right imager `baseline` along its +x, both rendered
   at the matching resolution (the camera scaled by round(matching_width / width):
   424x240 -> 848x480, f 217 -> 433 px, so 3 m is 7.2 px of disparity and a
   0.1 px matching error 1.4%; at 424 px it would be 2.8%);
3. auto exposure, IR read noise, 8-bit quantisation;
4. StereoSGBM, left-right check, Lucas-Kanade subpixel refinement
   (`sim.sensors.stereo_match`), z = f B / d;
5. the median of each block of valid matching pixels gives the output pixel;
   range limits and 1 mm quantisation.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from sim.camera import CameraSpec
from sim.mitsuba.scene import choose_variant, load_mitsuba
from sim.sensors.active_stereo_config import ActiveStereoConfig
from sim.sensors.ir_render import ir_scene
from sim.sensors.stereo_match import MatcherParams, block_median, disparity_to_depth, dot_pattern, match


class StereoResult(NamedTuple):
    """Everything one measurement produced.

    depth: (H, W) float32 m at the camera's resolution, 0 = no return.
    disparity: (Hm, Wm) float32 px at the matching resolution, NaN = no match.
    left, right: (Hm, Wm) uint8 IR images.
    K_match: (3, 3) intrinsics of the IR images.
    """

    depth: np.ndarray
    disparity: np.ndarray
    left: np.ndarray
    right: np.ndarray
    K_match: np.ndarray


def right_camera_pose(T_world_cam: np.ndarray, baseline: float) -> np.ndarray:
    """The right imager: the left one moved `baseline` m along its own +x (OpenCV)."""
    T = np.array(T_world_cam, dtype=np.float64, copy=True)
    T[:3, 3] += baseline * T[:3, 0]
    return T


class ActiveStereoSensor:
    """A rendered active-stereo depth camera.

    Args:
        cfg: its parameters (`pbr_config("d435-pbr")`).
        variant: Mitsuba variant, a JIT one (llvm_ad_rgb, cuda_*); default
            `sim.mitsuba.scene.choose_variant()`.

    Raises:
        ValueError: cfg is not an ActiveStereoConfig.
    """

    def __init__(self, cfg: ActiveStereoConfig, variant: str | None = None) -> None:
        if not isinstance(cfg, ActiveStereoConfig):
            raise ValueError(f"ActiveStereoSensor needs an ActiveStereoConfig (pbr_config(...)), got "
                             f"{type(cfg).__name__}")
        self.cfg = cfg
        self._variant = variant
        h = round(cfg.pattern_width * math.tan(math.radians(cfg.projector_vfov_deg) / 2)
                  / math.tan(math.radians(cfg.projector_hfov_deg) / 2))
        self.pattern = dot_pattern(np.random.default_rng(cfg.pattern_seed), (max(1, h), cfg.pattern_width),
                                   min(cfg.dots, max(1, h) * cfg.pattern_width),
                                   dot_sigma=cfg.dot_sigma)

    def match_scale(self, width: int) -> int:
        """IR (matching) pixels per output pixel along each axis."""
        return max(1, round(self.cfg.matching_width / width))

    def measure_in_scene(self, frame, model, data, camera: CameraSpec, rng: np.random.Generator) -> np.ndarray:
        """`measure_scene` from the frame's pose, as `DepthSensor.measure_in_scene`."""
        return self.measure_scene(model, data, frame.T_world_cam, camera, rng)

    def measure_scene(self, model, data, T_world_cam: np.ndarray, camera: CameraSpec,
                      rng: np.random.Generator) -> np.ndarray:
        """Sensor depth (camera.height, camera.width) float32 m, planar z; 0.0 = no return."""
        return self.measure_scene_full(model, data, T_world_cam, camera, rng).depth

    def measure_scene_full(self, model, data, T_world_cam: np.ndarray, camera: CameraSpec,
                           rng: np.random.Generator) -> StereoResult:
        """As `measure_scene`, plus the IR pair and the disparity (for figures and tests).

        Args:
            model, data: the compiled world and its state (kinematics up to date).
            T_world_cam: (4, 4) OpenCV pose of the left imager (the frame camera).
            camera: resolution and fovy of the output.
            rng: seeds the path tracer and the IR noise; the same seed -> the same depth.
        """
        cfg = self.cfg
        s = self.match_scale(camera.width)
        w, h = camera.width * s, camera.height * s
        K = camera.K.copy()
        K[:2] *= s
        left_f, right_f = self.render_ir(model, data, T_world_cam, K, w, h, int(rng.integers(2**31 - 2)))
        left, right = self.expose(left_f, right_f, rng)
        f = float(K[0, 0])
        params = MatcherParams(num_disparities=self.num_disparities(f), block_size=cfg.block_size,
                               uniqueness=cfg.uniqueness, lr_max_diff=cfg.lr_max_diff,
                               speckle_window=cfg.speckle_window, refine_iters=cfg.refine_iters,
                               min_texture=cfg.texture_threshold_dn)
        disparity = match(left, right, params)
        z = block_median(disparity_to_depth(disparity, f, cfg.baseline), s)
        with np.errstate(invalid="ignore"):
            ok = (z >= cfg.min_range) & (z <= cfg.max_range)  # False on NaN
        depth = np.where(ok, z, np.float32(0.0)).astype(np.float32)
        if cfg.depth_unit > 0:
            unit = np.float32(cfg.depth_unit)
            depth = (np.round(depth / unit) * unit).astype(np.float32)
        return StereoResult(depth, disparity, left, right, K)

    def num_disparities(self, focal_px: float) -> int:
        """Disparity search range covering min_range, rounded up to OpenCV's multiple of 16."""
        d_max = focal_px * self.cfg.baseline / self.cfg.min_range
        return int(16 * math.ceil((d_max + 1.0) / 16.0))

    def render_ir(self, model, data, T_world_cam: np.ndarray, K: np.ndarray, width: int, height: int,
                  seed: int) -> tuple[np.ndarray, np.ndarray]:
        """Linear IR radiance of the left and right imagers, (height, width) float32 each.

        Raises:
            ValueError: the Mitsuba variant is scalar (the IR integrator needs a JIT one).
        """
        mi = self._mitsuba()
        T_right = right_camera_pose(T_world_cam, self.cfg.baseline)
        scene, left, right = ir_scene(model, data, self.cfg, T_world_cam, T_right, K, width, height, self.pattern)
        images = []
        for k, sensor in enumerate((left, right)):
            img = mi.render(scene, sensor=sensor, seed=2 * seed + k, spp=self.cfg.spp)
            images.append(np.array(img, dtype=np.float32)[..., 0])
        return images[0], images[1]

    def expose(self, left: np.ndarray, right: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Auto exposure (the left image's exposure_percentile -> exposure_level, both
        imagers alike), Gaussian read noise, 8-bit saturation and quantisation."""
        cfg = self.cfg
        ref = float(np.percentile(left, cfg.exposure_percentile))
        gain = cfg.exposure_level / ref if ref > 0 else 1.0
        out = []
        for img in (left, right):
            dn = img * np.float32(gain)
            if cfg.ir_noise_dn > 0:
                dn += rng.standard_normal(img.shape, dtype=np.float32) * np.float32(cfg.ir_noise_dn)
            out.append(np.clip(np.rint(dn), 0, 255).astype(np.uint8))
        return out[0], out[1]

    def _mitsuba(self):
        mi = load_mitsuba(self._variant or choose_variant())
        if mi.variant().startswith("scalar"):
            raise ValueError(f"{self.cfg.preset} renders with a vectorised Mitsuba variant (llvm_ad_rgb needs "
                             f"libLLVM 19, e.g. DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so); "
                             f"got {mi.variant()!r}, where its Python integrator would run once per sample")
        return mi
