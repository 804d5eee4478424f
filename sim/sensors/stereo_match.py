"""Active-stereo image processing: the projector's dot pattern and the matcher
(OpenCV semi-global matching, a left-right consistency check, disparity -> depth).

Pure numpy/OpenCV, no renderer: `sim.sensors.active_stereo` renders the IR pair
and calls these. Images are rectified (the right camera is the left one moved
along +x), so a point at depth z appears d = f B / z pixels further left in the
right image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


def dot_pattern(rng: np.random.Generator, shape: tuple[int, int], dots: int, supersample: int = 3,
                dot_sigma: float = 0.35, min_brightness: float = 0.5) -> np.ndarray:
    """A pseudo-random dot pattern: `dots` Gaussian spots at uniform random positions
    over an (H, W) grid of pattern cells, drawn on a bitmap `supersample` x finer.

    Spots are Gaussians of std `dot_sigma` cells (the projector optics blur its
    emitters), so a bilinearly filtered bitmap varies smoothly and a few samples per
    pixel integrate it with little noise. Each dot's peak is uniform in
    [min_brightness, 1] (real projector dots differ in power, which also makes
    windows more distinctive); overlapping dots add, clipped at 1.

    Returns:
        (H * supersample, W * supersample) float32 in [0, 1].
    """
    h, w = shape
    if not 0 < dots <= h * w:
        raise ValueError(f"dots={dots!r}: expected 1..{h * w} for a {w}x{h} pattern")
    s = int(supersample)
    out = np.zeros((h * s, w * s), np.float32)
    xy = rng.random((dots, 2)) * np.array([w, h])  # cell units
    peak = rng.uniform(min_brightness, 1.0, size=dots)
    sigma = dot_sigma * s  # bitmap texels
    r = int(math.ceil(3 * sigma))
    cx, cy = xy[:, 0] * s - 0.5, xy[:, 1] * s - 0.5  # centre in texel index coordinates
    ix, iy = np.floor(cx).astype(np.int64), np.floor(cy).astype(np.int64)
    for dy in range(-r, r + 2):
        for dx in range(-r, r + 2):
            x, y = ix + dx, iy + dy
            ok = (x >= 0) & (x < w * s) & (y >= 0) & (y < h * s)
            g = peak * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * sigma * sigma))
            np.add.at(out, (y[ok], x[ok]), g[ok].astype(np.float32))
    return np.minimum(out, 1.0, out=out)


@dataclass(frozen=True)
class MatcherParams:
    """Semi-global matcher settings (pixels at the matching resolution).

    Attributes:
        num_disparities: disparity search range 0 .. num_disparities - 1 (a multiple of 16).
        block_size: matching window (odd).
        uniqueness: % by which the best cost must beat the second best.
        lr_max_diff: the left-right check drops pixels where |dL(x) - dR(x - dL(x))|
            exceeds this (px); < 0 disables the check.
        speckle_window: disparity blobs smaller than this (px) are dropped (0 = off).
        speckle_range: disparity step (px) that separates blobs for that filter.
        refine_iters: Lucas-Kanade iterations that refine SGBM's subpixel disparity
            (0 = keep SGBM's parabola fit, which locks towards integers by up to 0.3 px).
        refine_sigma: Gaussian blur (px) of both images before refining (widens the
            basin of the 1-2 px dots).
        min_texture: pixels whose left-image window has a grey-level std below this
            (8-bit levels) are dropped: too little signal over the noise for a match
            to mean anything (RealSense's texture threshold). 0 = off.
    """

    num_disparities: int = 96
    block_size: int = 7
    uniqueness: int = 10
    lr_max_diff: float = 1.0
    speckle_window: int = 100
    speckle_range: float = 1.0
    refine_iters: int = 3
    refine_sigma: float = 1.0
    min_texture: float = 0.0

    def __post_init__(self) -> None:
        if self.num_disparities < 16 or self.num_disparities % 16:
            raise ValueError(f"MatcherParams.num_disparities={self.num_disparities!r}: expected a positive "
                             "multiple of 16")
        if self.block_size < 1 or self.block_size % 2 == 0 or self.block_size > 31:
            raise ValueError(f"MatcherParams.block_size={self.block_size!r}: expected an odd number in 1..31")
        if not 0 <= self.uniqueness <= 100:
            raise ValueError(f"MatcherParams.uniqueness={self.uniqueness!r}: expected 0..100")
        if not 0 <= self.refine_iters <= 20:
            raise ValueError(f"MatcherParams.refine_iters={self.refine_iters!r}: expected 0..20")


def _sgbm(params: MatcherParams) -> cv2.StereoSGBM:
    b = params.block_size
    return cv2.StereoSGBM.create(
        minDisparity=0, numDisparities=params.num_disparities, blockSize=b,
        P1=8 * b * b, P2=32 * b * b, disp12MaxDiff=-1,  # our own LR check below
        uniquenessRatio=params.uniqueness, speckleWindowSize=params.speckle_window,
        speckleRange=max(1, int(round(16 * params.speckle_range))), mode=cv2.StereoSGBM_MODE_SGBM_3WAY)


def _raw_disparity(matcher: cv2.StereoSGBM, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Subpixel disparity (float32 px) of `left`'s pixels, NaN where SGBM found none."""
    d = matcher.compute(left, right).astype(np.float32) / 16.0  # fixed point, 4 fractional bits
    d[d < 0] = np.nan  # OpenCV marks invalid pixels with minDisparity - 1
    return d


def _right_disparity(matcher: cv2.StereoSGBM, left: np.ndarray, right: np.ndarray,
                     params: MatcherParams) -> np.ndarray:
    """Disparity of `right`'s pixels (match at x + d in `left`), NaN where none.

    Matched as the mirrored pair with the roles swapped. SGBM leaves the first
    num_disparities columns of its reference image unmatched; mirrored, that band
    would sit at the right edge, which a real left-referenced D435 does measure
    (only its left band is invalid). So the mirrored pair is padded by that band
    first and the padding cropped off again.
    """
    pad = params.num_disparities
    mirrored = [cv2.copyMakeBorder(np.ascontiguousarray(img[:, ::-1]), 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0)
                for img in (right, left)]
    return _raw_disparity(matcher, *mirrored)[:, pad:][:, ::-1]


def lr_consistent(d_left: np.ndarray, d_right: np.ndarray, max_diff: float) -> np.ndarray:
    """Boolean (H, W): the left disparity agrees with the right view's disparity at
    the pixel it maps to, |dL(x) - dR(x - dL(x))| <= max_diff (False where either is NaN).

    Args:
        d_left: (H, W) disparity of the left image (match at x - d in the right one).
        d_right: (H, W) disparity of the right image (match at x + d in the left one).
    """
    h, w = d_left.shape
    x = np.arange(w, dtype=np.float32)[None, :]
    with np.errstate(invalid="ignore"):
        xr = np.rint(x - d_left)
        inside = (xr >= 0) & (xr < w)
    xr = np.where(inside, xr, 0).astype(np.intp)
    dr = np.take_along_axis(d_right, xr, axis=1)
    with np.errstate(invalid="ignore"):
        return inside & (np.abs(d_left - dr) <= max_diff)


def match(left: np.ndarray, right: np.ndarray, params: MatcherParams) -> np.ndarray:
    """Disparity of a rectified 8-bit pair, left-right checked.

    The right view's disparity comes from matching the mirrored pair with the roles
    swapped (mirroring turns "match to the right" into "match to the left").

    Args:
        left, right: (H, W) uint8 IR images, right camera displaced along +x.
    Returns:
        (H, W) float32 disparity in pixels (1/16 px steps), NaN = no match.
    """
    if left.shape != right.shape or left.dtype != np.uint8 or right.dtype != np.uint8:
        raise ValueError(f"match needs two uint8 images of one shape, got {left.dtype}{left.shape} and "
                         f"{right.dtype}{right.shape}")
    matcher = _sgbm(params)
    d_left = _raw_disparity(matcher, left, right)
    if params.min_texture > 0:
        d_left[window_std(left, params.block_size) < params.min_texture] = np.nan
    if params.lr_max_diff >= 0:
        d_left[~lr_consistent(d_left, _right_disparity(matcher, left, right, params), params.lr_max_diff)] = np.nan
    if params.refine_iters > 0:
        d_left = refine_disparity(left, right, d_left, params.block_size, params.refine_iters,
                                  params.refine_sigma)
    return d_left


def window_std(image: np.ndarray, window: int) -> np.ndarray:
    """(H, W) float32 grey-level std over a `window` x `window` box around each pixel."""
    x = image.astype(np.float32)
    mean = cv2.blur(x, (window, window))
    var = cv2.blur(x * x, (window, window)) - mean * mean
    return np.sqrt(np.maximum(var, 0.0))


def refine_disparity(left: np.ndarray, right: np.ndarray, disparity: np.ndarray, window: int,
                     iters: int, sigma: float) -> np.ndarray:
    """Subpixel refinement by 1-D Lucas-Kanade over a `window` x `window` box.

    With R_w(x) = R(x - d) and g = dR/dx at x - d, one step is
    d += sum(g (R_w - L)) / sum(g^2) over the window. Pixels whose total update
    exceeds one pixel (no texture, or a wrong SGBM match) become NaN.

    Returns:
        (H, W) float32 disparity, NaN where `disparity` is NaN or refinement failed.
    """
    lf = cv2.GaussianBlur(left.astype(np.float32), (0, 0), sigma)
    rf = cv2.GaussianBlur(right.astype(np.float32), (0, 0), sigma)
    grad = cv2.Sobel(rf, cv2.CV_32F, 1, 0, ksize=1, scale=0.5)  # central difference
    h, w = left.shape
    xs = np.broadcast_to(np.arange(w, dtype=np.float32)[None, :], (h, w))
    ys = np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w)).copy()
    valid = np.isfinite(disparity)
    start = np.where(valid, disparity, np.float32(0.0)).astype(np.float32)
    d = start.copy()
    box = (window, window)
    for _ in range(iters):
        mapx = xs - d
        rw = cv2.remap(rf, mapx, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        g = cv2.remap(grad, mapx, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        num = cv2.boxFilter(g * (rw - lf), -1, box, normalize=False)
        den = cv2.boxFilter(g * g, -1, box, normalize=False)
        d += np.clip(num / np.maximum(den, np.float32(1e-3)), -0.5, 0.5)
    d[~valid | (np.abs(d - start) > 1.0)] = np.nan
    return d


def disparity_to_depth(disparity: np.ndarray, focal_px: float, baseline: float) -> np.ndarray:
    """Planar depth z = f B / d (float32 m); NaN where the disparity is NaN or <= 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.float32(focal_px * baseline) / disparity
        z[~(disparity > 0)] = np.nan
    return z.astype(np.float32, copy=False)


def block_median(values: np.ndarray, factor: int, min_valid: int | None = None) -> np.ndarray:
    """Downsample (H*f, W*f) -> (H, W) by the median of each f x f block's finite values.

    Blocks with fewer than `min_valid` finite values (default: half the block) are NaN,
    so a lone match in a mostly invalid block does not survive.
    """
    if factor == 1:
        return values.astype(np.float32, copy=True)
    h, w = values.shape[0] // factor, values.shape[1] // factor
    if (h * factor, w * factor) != values.shape:
        raise ValueError(f"block_median: shape {values.shape} is not a multiple of {factor}")
    blocks = values.reshape(h, factor, w, factor).transpose(0, 2, 1, 3).reshape(h, w, factor * factor)
    need = (factor * factor + 1) // 2 if min_valid is None else min_valid
    count = np.isfinite(blocks).sum(axis=2)
    out = np.full((h, w), np.nan, np.float32)
    ok = count >= max(1, need)
    if ok.any():
        out[ok] = np.nanmedian(blocks[ok], axis=1)
    return out
