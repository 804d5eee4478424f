"""Per-pixel quantities the sensor models need: incidence angle from a depth map,
Fresnel reflectance, depth discontinuities, local image contrast and smooth
seeded random fields. All float32 numpy/OpenCV, vectorised; nothing here draws
randomness except `smooth_normal` / `lowres_normal`.
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


@lru_cache(maxsize=16)
def _ray_grid(height: int, width: int, fx: float, fy: float, cx: float, cy: float):
    """Normalised ray coordinates qx = (u + 0.5 - cx)/fx, qy likewise, float32 (1,W), (H,1),
    and 1 + qx^2 + qy^2 (H, W)."""
    qx = ((np.arange(width, dtype=np.float64) + 0.5 - cx) / fx).astype(np.float32)[None, :]
    qy = ((np.arange(height, dtype=np.float64) + 0.5 - cy) / fy).astype(np.float32)[:, None]
    return qx, qy, (qx * qx + qy * qy + np.float32(1.0))


def _one_sided_gradient(z: np.ndarray, axis: int) -> np.ndarray:
    """Derivative along `axis` taking the smaller of the forward/backward differences,
    so a pixel next to a depth jump gets the slope of its own surface."""
    d = np.diff(z, axis=axis)
    fwd = np.empty_like(z)
    back = np.empty_like(z)
    if axis == 1:
        fwd[:, :-1] = d
        fwd[:, -1] = d[:, -1]
        back[:, 1:] = d
        back[:, 0] = d[:, 0]
    else:
        fwd[:-1] = d
        fwd[-1] = d[-1]
        back[1:] = d
        back[0] = d[0]
    # arithmetic select (back + m (fwd - back)): no branchy np.where on noisy masks
    take_fwd = np.abs(fwd) < np.abs(back)
    fwd -= back
    fwd *= take_fwd
    fwd += back
    return fwd


def incidence_cos(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Cosine of the angle between each pixel ray and the surface normal, (H, W) float32.

    With P = z q (q = [qx, qy, 1]) the normal is n ~ [-fx z_u, -fy z_v, fx z_u qx +
    fy z_v qy + z] and n.q = z, so cos = z / (|n| |q|). Pixels without a finite
    depth get 0 (grazing).
    """
    h, w = depth.shape
    qx, qy, q2 = _ray_grid(h, w, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))
    finite = np.isfinite(depth)
    z = np.where(finite, depth, np.float32(0.0)).astype(np.float32, copy=False)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        a = _one_sided_gradient(z, 1) * np.float32(K[0, 0])
        b = _one_sided_gradient(z, 0) * np.float32(K[1, 1])
        nz = a * qx + b * qy + z
        norm2 = (a * a + b * b + nz * nz) * q2
        cos = z / np.sqrt(norm2)
    cos[~finite | ~np.isfinite(cos)] = 0.0
    return np.clip(cos, 0.0, 1.0, out=cos)


def decimated_K(K: np.ndarray, factor: int) -> np.ndarray:
    """Intrinsics of `image[::factor, ::factor]` (pixel centres at integer + 0.5)."""
    Kd = np.array(K, np.float64, copy=True)
    Kd[0, 0] /= factor
    Kd[1, 1] /= factor
    Kd[0, 2] = (K[0, 2] - 0.5) / factor + 0.5
    Kd[1, 2] = (K[1, 2] - 0.5) / factor + 0.5
    return Kd


def fresnel_reflectance(cos_i: np.ndarray, ior: float) -> np.ndarray:
    """Unpolarised Fresnel reflectance of an air -> glass interface, same shape as cos_i."""
    cos_i = np.clip(cos_i, 0.0, 1.0)
    sin_t2 = (1.0 - cos_i * cos_i) / (ior * ior)
    cos_t = np.sqrt(np.maximum(0.0, 1.0 - sin_t2))
    rs = (cos_i - ior * cos_t) / (cos_i + ior * cos_t + 1e-12)
    rp = (ior * cos_i - cos_t) / (ior * cos_i + cos_t + 1e-12)
    return 0.5 * (rs * rs + rp * rp)


def depth_edges(z: np.ndarray, jump_rel: float) -> tuple[np.ndarray, np.ndarray]:
    """Discontinuities between horizontal / vertical neighbours.

    Returns boolean (H, W-1) and (H-1, W): |z[a] - z[b]| > jump_rel * min(z[a], z[b]),
    evaluated as |log z[a] - log z[b]| > log(1 + jump_rel) (the same test, one log
    instead of a min and a product per axis). NaN depths never count as a jump partner.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        lz = np.log(z)
        thr = np.float32(math.log1p(jump_rel))
        jh = lz[:, 1:] - lz[:, :-1]
        np.abs(jh, out=jh)
        jv = lz[1:, :] - lz[:-1, :]
        np.abs(jv, out=jv)
        return jh > thr, jv > thr


def glass_edge_distance(depth: np.ndarray, glass: np.ndarray) -> np.ndarray:
    """Distance (px, float32 (H, W)) of each glass pixel to the nearest glass edge:
    the silhouette against a non-glass neighbour or a depth jump between glass
    pixels (rims, the far wall seen through an opening). Large off glass."""
    rows, cols = np.flatnonzero(glass.any(axis=1)), np.flatnonzero(glass.any(axis=0))
    pad = 2
    r0, r1 = max(0, rows[0] - pad), min(glass.shape[0], rows[-1] + 1 + pad)
    c0, c1 = max(0, cols[0] - pad), min(glass.shape[1], cols[-1] + 1 + pad)
    gm = glass[r0:r1, c0:c1].view(np.uint8)
    edge = (gm & ~cv2.erode(gm, _CROSS)).view(bool)  # 4-neighbour boundary; image border is no edge
    jh, jv = depth_edges(depth[r0:r1, c0:c1], 0.05)
    edge[:, 1:] |= jh
    edge[:, :-1] |= jh
    edge[1:, :] |= jv
    edge[:-1, :] |= jv
    edge &= gm.view(bool)
    dist = np.full(glass.shape, np.float32(1e6), np.float32)
    if edge.any():
        dist[r0:r1, c0:c1] = cv2.distanceTransform((~edge).view(np.uint8), cv2.DIST_L2, 3)
    return dist


def local_contrast(rgb: np.ndarray, grid: tuple[int, int], window_px: float) -> np.ndarray:
    """Passive texture the stereo matcher sees: std of the grey level (0-1) inside a
    `window_px` window, averaged over the cells of a (gh, gw) grid. Float32 (gh, gw)."""
    h, w = rgb.shape[:2]
    f = 2 if min(h, w) >= 64 else 1  # half resolution: texture statistics, not detail
    small = cv2.resize(rgb, (w // f, h // f), interpolation=cv2.INTER_AREA) if f > 1 else rgb
    grey = cv2.cvtColor(np.ascontiguousarray(small), cv2.COLOR_RGB2GRAY).astype(np.float32) * np.float32(1.0 / 255.0)
    k = max(3, int(round(window_px / f)) | 1)
    mean = cv2.blur(grey, (k, k))
    var = cv2.blur(grey * grey, (k, k)) - mean * mean
    std = np.sqrt(np.maximum(var, 0.0))
    return cv2.resize(std, (grid[1], grid[0]), interpolation=cv2.INTER_AREA)


@lru_cache(maxsize=16)
def _bilinear_std(height: int, width: int, lo_h: int, lo_w: int) -> np.ndarray:
    """Std of cv2 bilinear upsampling of iid unit normals, (H, W) float32."""
    def axis_var(n_out: int, n_in: int) -> np.ndarray:
        s = (np.arange(n_out) + 0.5) * (n_in / n_out) - 0.5
        a = s - np.floor(s)
        var = (1 - a) ** 2 + a ** 2
        var[(s < 0) | (s > n_in - 1)] = 1.0  # clamped at the border
        return var
    return np.sqrt(np.outer(axis_var(height, lo_h), axis_var(width, lo_w))).astype(np.float32)


@lru_cache(maxsize=16)
def _inv_bilinear_std(height: int, width: int, lo_h: int, lo_w: int) -> np.ndarray:
    return (1.0 / _bilinear_std(height, width, lo_h, lo_w)).astype(np.float32)


def field_grid(shape: tuple[int, int], corr_px: float) -> tuple[int, int]:
    """Node grid (gh, gw) of a smooth field with one node per `corr_px` pixels."""
    h, w = shape
    return max(2, int(np.ceil(h / corr_px)) + 1), max(2, int(np.ceil(w / corr_px)) + 1)


def upsample(lo: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Bilinear upsampling of a node grid to (H, W) (cv2 pixel-centre convention)."""
    return cv2.resize(lo, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)


def normal_f32(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Standard normals, float32, by the Box-Muller transform of float32 uniforms
    (exact N(0, 1); about twice as fast here as numpy's float32 ziggurat)."""
    n = int(np.prod(shape))
    u = rng.random((2, (n + 1) // 2), dtype=np.float32)
    r = np.log1p(-u[0])  # 1 - u in (0, 1]: finite
    r *= np.float32(-2.0)
    np.sqrt(r, out=r)
    a = u[1]
    a *= np.float32(2.0 * np.pi)
    out = np.empty(2 * r.size, np.float32)
    np.multiply(r, np.cos(a), out=out[:r.size])
    np.multiply(r, np.sin(a), out=out[r.size:])
    return out[:n].reshape(shape)


def normal_cdf(x: np.ndarray) -> np.ndarray:
    """Phi(x) by the tanh approximation (|error| < 2e-4), float32; 8x faster than
    scipy's ndtr. Used only to turn a smooth N(0, 1) field into uniform variates."""
    x = np.asarray(x, np.float32)
    t = np.tanh(np.float32(0.7978845608) * (x + np.float32(0.044715) * x * x * x))
    return np.float32(0.5) * (np.float32(1.0) + t)


def lowres_normal(rng: np.random.Generator, shape: tuple[int, int], corr_px: float) -> tuple[np.ndarray, np.ndarray]:
    """A smooth N(0, 1) field and its node grid: ((H, W) float32, (gh, gw) float32).

    A grid of unit normals (one node per `corr_px` pixels) is upsampled bilinearly and
    renormalised to unit variance, so `g < ndtri(p)` marks a fraction p of pixels, in blobs.
    """
    lo = normal_f32(rng, field_grid(shape, corr_px))
    g = upsample(lo, shape)
    g *= _inv_bilinear_std(shape[0], shape[1], lo.shape[0], lo.shape[1])
    return g, lo


def smooth_normal(rng: np.random.Generator, shape: tuple[int, int], blob_px: float) -> np.ndarray:
    """Spatially correlated field with N(0, 1) marginals, (H, W) float32 (see `lowres_normal`)."""
    return lowres_normal(rng, shape, blob_px)[0]
