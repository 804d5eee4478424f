"""Depth-sensor failure models: what an active-stereo or ToF camera returns for a
rendered frame, glass, mirrors and specular metal included.

Pipeline per frame (vectorised numpy/OpenCV, float32):
1. per pixel, which surface the return comes from: the first surface, the surface
   behind glass (leakage), the glass itself (Fresnel highlight, or an edge inside
   the matcher's window), the virtual surface behind a mirror, or none (dropout),
   decided by incidence-angle-, texture- and edge-dependent rates (the edge terms
   fading with the glass's range) drawn from a smooth random field;
2. geometry-driven holes: stereo occlusion (pixels the right imager cannot see),
   lateral jitter and flying pixels at depth discontinuities;
3. measurement noise (stereo: in disparity at the native matching resolution,
   correlated over the matching window, then quantised; ToF: the Nguyen law,
   multipath bias, low-signal dropout), output quantisation and the range limits.

Smooth quantities (incidence angle, texture, dropout rates) are computed on a
half-resolution or node grid and upsampled: they vary on the scale of the blobs,
and this keeps a 424x240 frame at a few milliseconds.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy.special import ndtri

from sim.frame import Frame
from sim.sensors.config import SensorConfig
from sim.sensors.fields import (decimated_K, depth_edges, field_grid, fresnel_reflectance, glass_edge_distance,
                                incidence_cos, local_contrast, lowres_normal, normal_cdf, normal_f32, upsample)
from worlds.optics import CLASS_INDEX

# Codes of `measure_with_kind`'s kind map (int8).
DROPOUT, SURFACE, LEAK, MIRROR_VIRTUAL, FLYING = 0, 1, 2, 3, 4
KIND_NAMES: dict[int, str] = {DROPOUT: "dropout", SURFACE: "surface", LEAK: "leak",
                              MIRROR_VIRTUAL: "mirror_virtual", FLYING: "flying"}

_OPAQUE, _TRANSPARENT = CLASS_INDEX["opaque"], CLASS_INDEX["transparent"]
_MIRROR, _SPECULAR = CLASS_INDEX["mirror"], CLASS_INDEX["specular"]
_P_EPS = 1e-9  # probabilities are clipped to [eps, 1 - eps] before ndtri
_LUT_SIZE = 4097  # cos bins of the glass rate tables (steps of 2.4e-4)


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
        self._glass_lut = self._glass_rates(np.linspace(0.0, 1.0, _LUT_SIZE))

    def _glass_rates(self, cos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Chances of a glass-surface and of a leak return at incidence cosines `cos`
        (before edges): Fresnel R(theta) / R(0) in a specular lobe, and the two-interface
        transmission (T(theta) / T(0))^2; none beyond the grazing silhouette. float32."""
        cfg = self.cfg
        r0 = float(fresnel_reflectance(np.ones(1), cfg.glass_ior)[0])
        theta = np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))
        r = fresnel_reflectance(cos, cfg.glass_ior)
        lobe = np.exp(-((theta / cfg.glass_specular_lobe_deg) ** 2))
        p_surf = np.clip(cfg.glass_surface_prob * (r / r0) * lobe, 0.0, 1.0)
        p_leak = cfg.glass_leak_prob * ((1 - r) / (1 - r0)) ** 2
        silhouette = theta > cfg.glass_grazing_deg
        p_surf[silhouette] = 0.0
        p_leak[silhouette] = 0.0
        return p_surf.astype(np.float32), p_leak.astype(np.float32)

    def measure_in_scene(self, frame: Frame, model, data, camera, rng: np.random.Generator) -> np.ndarray:
        """`measure(frame, rng)`; the scene arguments are for sensors that re-render it
        (`ActiveStereoSensor`), so a caller can run either kind alike."""
        return self.measure(frame, rng)

    def measure(self, frame: Frame, rng: np.random.Generator) -> np.ndarray:
        """Sensor depth (H, W) float32 metres, planar z; 0.0 = no return."""
        return self._measure(frame, rng)[0]

    def measure_with_kind(self, frame: Frame, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Sensor depth as `measure` plus an (H, W) int8 map of where each return came
        from: 0 dropout, 1 surface, 2 leak (behind glass), 3 mirror virtual, 4 flying."""
        return self._measure(frame, rng)

    def match_scale(self, width: int) -> float:
        """Native matching pixels per rendered pixel (1 when matching_width is 0)."""
        return self.cfg.matching_width / width if self.cfg.matching_width > 0 else 1.0

    # -- ideal ---------------------------------------------------------------
    def _ideal(self, frame: Frame, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        finite = np.isfinite(frame.depth)
        depth = np.where(finite, frame.depth, 0.0).astype(np.float32)
        return depth, finite.astype(np.int8)

    # -- stereo / ToF ----------------------------------------------------------
    def _physical(self, frame: Frame, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.cfg
        shape = frame.depth.shape
        scale = self.match_scale(shape[1])
        # incidence on the half-resolution grid; full resolution by bilinear upsampling
        z_half = np.ascontiguousarray(frame.depth[::2, ::2])
        cos_half = incidence_cos(z_half, decimated_K(frame.K, 2))
        cos = upsample(cos_half, shape)
        g, _ = lowres_normal(rng, shape, cfg.blob_px)
        target, kind = self._choose_surfaces(frame, cos, z_half, cos_half, g, scale)
        if cfg.kind == "stereo" and cfg.occlusion_holes:
            kind[self._stereo_occluded(target, frame.K)] = DROPOUT  # geometry, before dropouts
        target[kind == DROPOUT] = np.nan
        jumps = depth_edges(target, cfg.edge_jump_rel)
        if cfg.flying_prob > 0:
            self._flying_pixels(target, kind, jumps, rng)
        if cfg.lateral_jitter_px > 0:
            self._jitter_edges(target, kind, jumps, rng)
        depth = self._noisy(target, z_half, cos_half, rng, float(frame.K[0, 0]) * scale, scale)
        if cfg.kind == "tof" and math.isfinite(cfg.signal_range):
            with np.errstate(divide="ignore", invalid="ignore"):
                signal = cos * (np.float32(cfg.signal_range) / target) ** 2
            depth[rng.random(shape, dtype=np.float32) < np.exp(-signal * signal)] = np.nan
        if cfg.depth_unit > 0:
            unit = np.float32(cfg.depth_unit)
            depth /= unit
            np.round(depth, out=depth)
            depth *= unit
        with np.errstate(invalid="ignore"):
            ok = (depth >= cfg.min_range) & (depth <= cfg.max_range)  # False on NaN
        bad = ~ok
        kind[bad] = DROPOUT
        depth[bad] = 0.0
        return depth.astype(np.float32, copy=False), kind

    def _choose_surfaces(self, frame: Frame, cos: np.ndarray, z_half: np.ndarray, cos_half: np.ndarray,
                         g: np.ndarray, scale: float):
        """Per pixel the surface the return comes from and its kind (before holes)."""
        cfg = self.cfg
        target = frame.depth.astype(np.float32, copy=True)
        kind = np.isfinite(target).astype(np.int8)
        cls = frame.classes
        drop = self._opaque_dropout(frame, z_half, cos_half, g, scale)
        if drop is not None:
            drop &= cls == _OPAQUE
            kind[drop] = DROPOUT

        tf, kf, gf = target.reshape(-1), kind.reshape(-1), g.reshape(-1)
        # flat indices of the non-opaque classes: small sets, so gathers are cheap
        special = np.flatnonzero(cls > _OPAQUE)
        sc = cls.reshape(-1)[special]
        gi, mi, si = special[sc == _TRANSPARENT], special[sc == _MIRROR], special[sc == _SPECULAR]
        if gi.size:
            # the angle-only rates come from tables over cos (fixed per config)
            bins = (cos.reshape(-1)[gi] * np.float32(_LUT_SIZE - 1) + np.float32(0.5)).astype(np.intp)
            p_surf, p_leak = self._glass_lut[0][bins], self._glass_lut[1][bins]
            half_window = 0.5 * cfg.match_window_px / scale  # rendered px
            edge_dist = fade = None
            if cfg.glass_edge_prob > 0 or cfg.glass_edge_contrast > 0:
                edge_dist = glass_edge_distance(frame.depth, cls == _TRANSPARENT).reshape(-1)[gi]
                fade = self._edge_fade(tf[gi])
            if cfg.glass_edge_prob > 0:
                band = edge_dist <= half_window
                p_surf[band] += (1.0 - p_surf[band]) * (np.float32(cfg.glass_edge_prob) * fade[band])
            p_leak = np.minimum(p_leak, 1.0 - p_surf)
            u = normal_cdf(gf[gi])
            behind = frame.depth_behind.reshape(-1)[gi]
            outcome = np.where(u < p_surf, SURFACE, np.where(u < p_surf + p_leak, LEAK, DROPOUT)).astype(np.int8)
            outcome[(outcome == LEAK) & ~np.isfinite(behind)] = DROPOUT
            leak = outcome == LEAK
            if cfg.glass_edge_contrast > 0:
                # window blend: an edge inside the correlation window pulls the matched
                # disparity towards the glass, weight kappa (1 - dist / half window) vs 1
                e = (np.float32(cfg.glass_edge_contrast) * fade[leak]
                     * np.maximum(0.0, 1.0 - edge_dist[leak] / half_window))
                b = 1.0 / (1.0 + e)
                zg = tf[gi[leak]]
                tf[gi[leak]] = (1.0 / ((1.0 - b) / zg + b / behind[leak])).astype(np.float32)
            else:
                tf[gi[leak]] = behind[leak]
            kf[gi] = outcome

        if mi.size:
            virtual = frame.depth_mirror.reshape(-1)[mi]
            hit = _below(gf[mi], cfg.mirror_virtual_prob) & np.isfinite(virtual)
            tf[mi[hit]] = virtual[hit]
            kf[mi] = np.where(hit, MIRROR_VIRTUAL, DROPOUT)

        if si.size:
            theta = np.degrees(np.arccos(cos.reshape(-1)[si]))
            drop = ((theta < cfg.specular_lobe_deg) | (theta > cfg.specular_grazing_deg)
                    | _below(gf[si], cfg.specular_dropout_prob))
            kf[si[drop]] = DROPOUT
        return target, kind

    def _edge_fade(self, z: np.ndarray) -> np.ndarray:
        """min(1, (glass_edge_range / z) ** glass_edge_falloff) per glass depth z, float32."""
        cfg = self.cfg
        if not math.isfinite(cfg.glass_edge_range) or cfg.glass_edge_falloff == 0:
            return np.ones(z.shape, np.float32)
        with np.errstate(divide="ignore"):
            ratio = np.float32(cfg.glass_edge_range) / z
        return np.minimum(np.float32(1.0), ratio ** np.float32(cfg.glass_edge_falloff))

    def _opaque_dropout(self, frame: Frame, z_half: np.ndarray, cos_half: np.ndarray, g: np.ndarray,
                        scale: float):
        """Boolean (H, W) opaque-return dropout, or None when every rate is zero.

        keep = (1 - base) (1 - textureless exp(-(c / c0)^2) min(1, (z / projector_range)^2))
        (1 - grazing ramp), evaluated on the blob grid (c: passive RGB contrast in the
        matching window; the projected pattern's contrast falls as 1 / z^2); a pixel
        drops where the smooth field falls below ndtri(1 - keep).
        """
        cfg = self.cfg
        texture = cfg.opaque_textureless_prob > 0
        grazing = cfg.opaque_grazing_deg < 90.0
        if not (texture or grazing):
            return _below(g, cfg.opaque_dropout_prob) if cfg.opaque_dropout_prob > 0 else None
        shape = frame.depth.shape
        grid = field_grid(shape, cfg.blob_px)
        size = (grid[1], grid[0])
        finite = np.isfinite(z_half)
        den = np.maximum(cv2.resize(finite.astype(np.float32), size, interpolation=cv2.INTER_AREA), 1e-6)

        def node_mean(x: np.ndarray) -> np.ndarray:  # mean over the finite pixels of each cell
            return cv2.resize(np.where(finite, x, np.float32(0.0)), size, interpolation=cv2.INTER_AREA) / den

        keep = np.full(grid, 1.0 - cfg.opaque_dropout_prob, np.float32)
        if texture:
            window = cfg.match_window_px / scale  # the matching window in rendered pixels
            c = local_contrast(frame.rgb, grid, window) / np.float32(cfg.texture_contrast)
            z = node_mean(z_half) / np.float32(cfg.projector_range)
            keep *= 1.0 - np.float32(cfg.opaque_textureless_prob) * np.exp(-c * c) * np.minimum(z * z, 1.0)
        if grazing:
            theta = np.degrees(np.arccos(np.clip(node_mean(cos_half), 0.0, 1.0)))
            keep *= 1.0 - np.clip((theta - cfg.opaque_grazing_deg) / (90.0 - cfg.opaque_grazing_deg), 0.0, 1.0)
        threshold = ndtri(np.clip(1.0 - keep, _P_EPS, 1.0 - _P_EPS)).astype(np.float32)
        return g < upsample(threshold, shape)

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

    def _jitter_edges(self, target: np.ndarray, kind: np.ndarray, jumps, rng) -> None:
        """Move depth edges laterally: pixels at a discontinuity copy a neighbour
        displaced by round(N(0, lateral_jitter_px)) in x and y."""
        flat = np.flatnonzero(self._touching(target.shape, jumps))
        if flat.size == 0:
            return
        h, w = target.shape
        rows, cols = np.divmod(flat, w)
        off = np.rint(normal_f32(rng, (2, flat.size)) * np.float32(self.cfg.lateral_jitter_px))
        src = np.clip(rows + off[0].astype(np.intp), 0, h - 1) * w + np.clip(cols + off[1].astype(np.intp), 0, w - 1)
        tf, kf = target.reshape(-1), kind.reshape(-1)
        tf[flat] = tf[src]
        kf[flat] = kf[src]

    def _stereo_occluded(self, target: np.ndarray, K: np.ndarray) -> np.ndarray:
        """Pixels of the left (reference) imager the right imager, B to the right,
        cannot see: shadows left of foreground edges and the left image band."""
        fb = np.float32(K[0, 0] * self.cfg.baseline)
        disp = fb / target  # 0 where nothing is hit (+inf)
        w = target.shape[1]
        xr = disp
        np.subtract(np.arange(w, dtype=np.float32)[None, :] + np.float32(0.5), disp, out=xr)
        # A pixel x is hidden when some x' > x has xr[x'] < xr[x] + 0.5; that needs
        # x' - x < disparity range + 0.5, so a one-sided running minimum of that
        # length (an erosion, fast in OpenCV) replaces the full suffix minimum.
        span = float(fb / np.min(target)) if np.isfinite(np.min(target)) else 0.0
        length = int(min(w - 1, math.ceil(span + 0.5) + 1))
        right_min = np.full_like(xr, np.inf)
        if length >= 1:
            right_min[:, :-1] = cv2.erode(np.ascontiguousarray(xr[:, 1:]), np.ones((1, length), np.uint8),
                                          anchor=(0, 0), borderType=cv2.BORDER_CONSTANT,
                                          borderValue=float(np.finfo(np.float32).max))
        return (right_min < xr + np.float32(0.5)) | (xr < 0)

    def _flying_pixels(self, target: np.ndarray, kind: np.ndarray, jumps, rng) -> None:
        """At a discontinuity the far pixel reports, with flying_prob, a depth
        uniformly between the two surfaces (mixed pixel / edge fattening)."""
        p = np.float32(self.cfg.flying_prob)
        w = target.shape[1]
        tf, kf = target.reshape(-1), kind.reshape(-1)
        jh, jv = jumps
        fh = np.flatnonzero(jh)
        first = np.concatenate([fh + fh // (w - 1), np.flatnonzero(jv)])  # flat index in (H, W)
        if first.size == 0:
            return
        second = first + np.concatenate([np.ones(fh.size, np.intp), np.full(first.size - fh.size, w, np.intp)])
        a, b = tf[first], tf[second]
        far = np.where(b > a, second, first)
        u = rng.random((2, first.size), dtype=np.float32)
        hit = u[0] < p
        near, farz = np.minimum(a, b), np.maximum(a, b)
        tf[far[hit]] = near[hit] + u[1][hit] * (farz[hit] - near[hit])
        kf[far[hit]] = FLYING

    def _noisy(self, z: np.ndarray, z_half: np.ndarray, cos_half: np.ndarray, rng, f_match: float,
               scale: float) -> np.ndarray:
        """Axial noise on valid (finite) depths; NaN stays NaN. Float32 (H, W).

        z_half, cos_half: first-surface depth and incidence on the half grid; f_match:
        the focal (px) at the matching resolution; scale: native px per rendered px.
        Stereo noise is drawn correlated over half the matching window.
        """
        cfg = self.cfg
        shape = z.shape
        with np.errstate(invalid="ignore", divide="ignore"):
            graze = None
            if cfg.grazing_noise > 0:
                # c / sqrt(z) theta^2 / (pi/2 - theta)^2 of the Nguyen law (m): smooth, so on
                # the half grid with the first-surface depth
                theta = np.minimum(np.arccos(cos_half), np.float32(math.radians(89.0)))
                ratio = theta / (np.float32(math.pi / 2) - theta)
                graze = (np.float32(cfg.grazing_noise) / np.sqrt(z_half)) * ratio * ratio
            if cfg.kind == "tof":
                n = normal_f32(rng, shape)  # per-pixel shot noise
                sigma = z - np.float32(cfg.tof_noise_z0)
                sigma *= sigma
                sigma *= np.float32(cfg.tof_noise_b)
                sigma += np.float32(cfg.tof_noise_a)
                if graze is not None:
                    sigma += upsample(np.nan_to_num(graze, nan=0.0, posinf=0.0), shape)
                out = z + sigma * n
                if cfg.multipath_gain > 0:
                    out += self._multipath(z)
                return out
            corr = 0.5 * cfg.match_window_px / scale  # rendered px
            n = (lowres_normal(rng, shape, corr)[0] if corr >= 1.0
                 else normal_f32(rng, shape))
            fb = np.float32(f_match * cfg.baseline)
            s = np.float32(cfg.subpixel_std)
            if graze is not None:
                # depth std -> disparity std: times fb / z^2; combined with s in quadrature
                gd = graze * fb / (z_half * z_half)
                gd *= gd
                gd += s * s
                n *= upsample(np.sqrt(np.nan_to_num(gd, nan=s * s, posinf=s * s)), shape)
            else:
                n *= s
            disp = fb / z
            disp += n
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
