"""Depth-sensor failure models: what an active-stereo or ToF camera returns for a
rendered frame, glass, mirrors and specular metal included.

Pipeline per frame (all vectorised numpy, float32):
1. per pixel, which surface the return comes from: the first surface, the surface
   behind glass (leakage), the virtual surface behind a mirror, or none (dropout),
   decided by incidence-angle-dependent rates drawn from a smooth random field;
2. geometry-driven holes: stereo occlusion (pixels the right imager cannot see),
   lateral jitter and flying pixels at depth discontinuities;
3. measurement noise (stereo: in disparity, then quantised; ToF: the Nguyen law,
   multipath bias, low-signal dropout), output quantisation and the range limits.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy.special import ndtr, ndtri

from sim.frame import Frame
from sim.sensors.config import SensorConfig
from sim.sensors.fields import depth_edges, fresnel_reflectance, incidence_cos, smooth_normal
from worlds.optics import CLASS_INDEX

# Codes of `measure_with_kind`'s kind map (int8).
DROPOUT, SURFACE, LEAK, MIRROR_VIRTUAL, FLYING = 0, 1, 2, 3, 4
KIND_NAMES: dict[int, str] = {DROPOUT: "dropout", SURFACE: "surface", LEAK: "leak",
                              MIRROR_VIRTUAL: "mirror_virtual", FLYING: "flying"}

_TRANSPARENT, _MIRROR, _SPECULAR = CLASS_INDEX["transparent"], CLASS_INDEX["mirror"], CLASS_INDEX["specular"]


def _below(g: np.ndarray, p: float) -> np.ndarray:
    """g < ndtri(p) for a N(0,1) field: True on a fraction p of pixels."""
    if p <= 0.0:
        return np.zeros(g.shape, bool)
    if p >= 1.0:
        return np.ones(g.shape, bool)
    return g < np.float32(ndtri(p))


class DepthSensor:
    """A seeded depth-sensor model.

    Args:
        cfg: the sensor's parameters (see `SensorConfig`).
    """

    def __init__(self, cfg: SensorConfig) -> None:
        if not isinstance(cfg, SensorConfig):
            raise ValueError(f"DepthSensor needs a SensorConfig, got {type(cfg).__name__}")
        self.cfg = cfg
        self._measure = {"ideal": self._ideal, "stereo": self._physical, "tof": self._physical}[cfg.kind]

    def measure(self, frame: Frame, rng: np.random.Generator) -> np.ndarray:
        """Sensor depth (H, W) float32 metres, planar z; 0.0 = no return."""
        return self._measure(frame, rng)[0]

    def measure_with_kind(self, frame: Frame, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Sensor depth as `measure` plus an (H, W) int8 map of where each return came
        from: 0 dropout, 1 surface, 2 leak (behind glass), 3 mirror virtual, 4 flying."""
        return self._measure(frame, rng)

    # -- ideal ---------------------------------------------------------------
    def _ideal(self, frame: Frame, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        finite = np.isfinite(frame.depth)
        depth = np.where(finite, frame.depth, 0.0).astype(np.float32)
        return depth, finite.astype(np.int8)

    # -- stereo / ToF ----------------------------------------------------------
    def _physical(self, frame: Frame, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.cfg
        shape = frame.depth.shape
        cos = incidence_cos(frame.depth, frame.K)
        g = smooth_normal(rng, shape, cfg.blob_px)
        target, kind = self._choose_surfaces(frame, cos, g)
        if cfg.kind == "stereo" and cfg.occlusion_holes:
            kind[self._stereo_occluded(target, frame.K)] = DROPOUT  # geometry, before dropouts
        target[kind == DROPOUT] = np.nan
        jumps = depth_edges(target, cfg.edge_jump_rel)
        if cfg.flying_prob > 0:
            self._flying_pixels(target, kind, jumps, rng)
        if cfg.lateral_jitter_px > 0:
            self._jitter_edges(target, kind, cos, jumps, rng)
        depth = self._noisy(target, cos, rng, float(frame.K[0, 0]))
        if cfg.kind == "tof" and math.isfinite(cfg.signal_range):
            with np.errstate(divide="ignore", invalid="ignore"):
                signal = cos * (np.float32(cfg.signal_range) / target) ** 2
            depth[rng.random(shape, dtype=np.float32) < np.exp(-signal * signal)] = np.nan
        if cfg.depth_unit > 0:
            depth = np.round(depth / np.float32(cfg.depth_unit)) * np.float32(cfg.depth_unit)
        with np.errstate(invalid="ignore"):
            ok = (depth >= cfg.min_range) & (depth <= cfg.max_range)  # False on NaN
        kind[~ok] = DROPOUT
        depth[~ok] = 0.0
        return depth.astype(np.float32, copy=False), kind

    def _choose_surfaces(self, frame: Frame, cos: np.ndarray, g: np.ndarray):
        """Per pixel the surface the return comes from and its kind (before holes)."""
        cfg = self.cfg
        target = frame.depth.astype(np.float32, copy=True)
        kind = np.isfinite(target).astype(np.int8)
        cls = frame.classes
        kind[(cls != _TRANSPARENT) & (cls != _MIRROR) & (cls != _SPECULAR) & _below(g, cfg.opaque_dropout_prob)] = DROPOUT

        glass = cls == _TRANSPARENT
        if glass.any():
            c = cos[glass]
            theta = np.degrees(np.arccos(c))
            r, r0 = fresnel_reflectance(c, cfg.glass_ior), float(fresnel_reflectance(np.ones(1), cfg.glass_ior)[0])
            lobe = np.exp(-((theta / cfg.glass_specular_lobe_deg) ** 2))
            p_surf = np.clip(cfg.glass_surface_prob * (r / r0) * lobe, 0.0, 1.0)
            p_leak = np.minimum(cfg.glass_leak_prob * ((1 - r) / (1 - r0)) ** 2, 1.0 - p_surf)
            silhouette = theta > cfg.glass_grazing_deg
            p_surf[silhouette] = 0.0
            p_leak[silhouette] = 0.0
            u = ndtr(g[glass])
            behind = frame.depth_behind[glass]
            outcome = np.where(u < p_surf, SURFACE, np.where(u < p_surf + p_leak, LEAK, DROPOUT)).astype(np.int8)
            outcome[(outcome == LEAK) & ~np.isfinite(behind)] = DROPOUT
            target[glass] = np.where(outcome == LEAK, behind, target[glass])
            kind[glass] = outcome

        mirror = cls == _MIRROR
        if mirror.any():
            virtual = frame.depth_mirror[mirror]
            hit = _below(g[mirror], cfg.mirror_virtual_prob) & np.isfinite(virtual)
            target[mirror] = np.where(hit, virtual, target[mirror])
            kind[mirror] = np.where(hit, MIRROR_VIRTUAL, DROPOUT)

        spec = cls == _SPECULAR
        if spec.any():
            theta = np.degrees(np.arccos(cos[spec]))
            drop = ((theta < cfg.specular_lobe_deg) | (theta > cfg.specular_grazing_deg)
                    | _below(g[spec], cfg.specular_dropout_prob))
            kind[spec] = np.where(drop, DROPOUT, kind[spec])
        return target, kind

    @staticmethod
    def _touching(shape: tuple[int, int], jumps) -> np.ndarray:
        """Boolean map of pixels on either side of a horizontal or vertical jump."""
        jh, jv = jumps
        touch = np.zeros(shape, bool)
        touch[:, 1:] |= jh
        touch[:, :-1] |= jh
        touch[1:, :] |= jv
        touch[:-1, :] |= jv
        return touch

    def _jitter_edges(self, target: np.ndarray, kind: np.ndarray, cos: np.ndarray, jumps, rng) -> None:
        """Move depth edges laterally: pixels at a discontinuity copy a neighbour
        displaced by round(N(0, lateral_jitter_px)) in x and y."""
        rows, cols = np.nonzero(self._touching(target.shape, jumps))
        if rows.size == 0:
            return
        off = np.rint(rng.standard_normal((2, rows.size), dtype=np.float32) * self.cfg.lateral_jitter_px)
        h, w = target.shape
        r2 = np.clip(rows + off[0].astype(np.intp), 0, h - 1)
        c2 = np.clip(cols + off[1].astype(np.intp), 0, w - 1)
        target[rows, cols] = target[r2, c2]
        kind[rows, cols] = kind[r2, c2]
        cos[rows, cols] = cos[r2, c2]

    def _stereo_occluded(self, target: np.ndarray, K: np.ndarray) -> np.ndarray:
        """Pixels of the left (reference) imager the right imager, B to the right,
        cannot see: shadows left of foreground edges and the left image band."""
        fb = np.float32(K[0, 0] * self.cfg.baseline)
        with np.errstate(divide="ignore", invalid="ignore"):
            disp = np.where(np.isfinite(target) & (target > 0), fb / target, np.float32(0.0))
        xr = np.arange(target.shape[1], dtype=np.float32)[None, :] + np.float32(0.5) - disp
        # suffix minimum of xr over the pixels strictly to the right (transposed:
        # accumulating along axis 0 vectorises across the rows)
        suffix = np.minimum.accumulate(np.ascontiguousarray(xr[:, ::-1].T), axis=0).T[:, ::-1]
        right_min = np.full_like(xr, np.inf)
        right_min[:, :-1] = suffix[:, 1:]
        return (right_min < xr + np.float32(0.5)) | (xr < 0)

    def _flying_pixels(self, target: np.ndarray, kind: np.ndarray, jumps, rng) -> None:
        """At a discontinuity the far pixel reports, with flying_prob, a depth
        uniformly between the two surfaces (mixed pixel / edge fattening)."""
        p = self.cfg.flying_prob
        for jump, axis in zip(jumps, (1, 0)):
            r, c = np.nonzero(jump)
            if r.size == 0:
                continue
            r1, c1 = (r, c + 1) if axis == 1 else (r + 1, c)
            a, b = target[r, c], target[r1, c1]
            far_is_1 = b > a
            fr, fc = np.where(far_is_1, r1, r), np.where(far_is_1, c1, c)
            u = rng.random((2, r.size), dtype=np.float32)
            hit = u[0] < p
            near, far = np.minimum(a, b), np.maximum(a, b)
            target[fr[hit], fc[hit]] = near[hit] + u[1][hit] * (far[hit] - near[hit])
            kind[fr[hit], fc[hit]] = FLYING

    def _noisy(self, z: np.ndarray, cos: np.ndarray, rng, fx: float) -> np.ndarray:
        """Axial noise on valid (finite) depths; NaN stays NaN. Float32 (H, W); fx in px."""
        cfg = self.cfg
        n = rng.standard_normal(z.shape, dtype=np.float32)
        # The angle term only matters beyond ~45 deg; evaluate it on those pixels.
        steep = np.flatnonzero(cos < np.float32(0.7071))
        theta = np.minimum(np.arccos(cos.ravel()[steep]), np.float32(math.radians(89.0)))
        with np.errstate(invalid="ignore", divide="ignore"):
            graze = np.float32(cfg.grazing_noise) / np.sqrt(z.ravel()[steep]) * (
                theta / (np.float32(math.pi / 2) - theta)) ** 2
            if cfg.kind == "tof":
                sigma = z - np.float32(cfg.tof_noise_z0)
                sigma *= sigma
                sigma *= np.float32(cfg.tof_noise_b)
                sigma += np.float32(cfg.tof_noise_a)
                sigma.ravel()[steep] += graze
                out = z + sigma * n
                if cfg.multipath_gain > 0:
                    out += self._multipath(z)
                return out
            fb = np.float32(fx * cfg.baseline)
            disp = fb / z
            noise = n * np.float32(cfg.subpixel_std)
            d_s = disp.ravel()[steep]
            noise.ravel()[steep] = n.ravel()[steep] * np.sqrt(
                np.float32(cfg.subpixel_std) ** 2 + (graze * d_s * d_s / fb) ** 2)
            disp += noise
            if cfg.disparity_step > 0:
                step = np.float32(cfg.disparity_step)
                disp /= step
                np.round(disp, out=disp)
                disp *= step
            disp[disp <= 0] = np.nan
            return fb / disp

    def _multipath(self, z: np.ndarray) -> np.ndarray:
        """ToF multipath bias: positive where a pixel is farther than its
        neighbourhood (concave corners), capped at multipath_max."""
        finite = np.isfinite(z)
        zf = np.where(finite, z, np.float32(0.0))
        w = finite.astype(np.float32)
        k = (9, 9)
        with np.errstate(invalid="ignore", divide="ignore"):
            local = cv2.blur(zf, k) / cv2.blur(w, k)
            bias = np.clip(np.float32(self.cfg.multipath_gain) * (z - local), 0.0, self.cfg.multipath_max)
        return np.where(finite, bias, np.float32(0.0)).astype(np.float32)
