"""Seeded augmentations of `Sample` records (numpy + OpenCV), keeping K consistent.

Geometry rules (pixel centres at integer + 0.5):
- resize by (sx, sy): fx, cx scale by sx; fy, cy by sy. Depth and masks use
  centre-aligned nearest neighbour (no mixing across depth edges).
- crop at (x0, y0): cx -= x0, cy -= y0.
- horizontal flip of a width-W image: u -> W - u, so cx -> W - cx and the skew
  changes sign; camera-frame points mirror x -> -x.
Every random choice comes from the `numpy.random.Generator` passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from optigeo.readers import Sample


def size_for_tokens(tokens: int, aspect: float, patch: int = 16) -> tuple[int, int]:
    """(H, W) in pixels, multiples of `patch`, with about `tokens` patches and W/H ~ aspect.

    The paper's token control, the one rule for the training resize, the model's input
    size (`PointMapModel.infer`) and the export size.
    """
    if tokens < 1 or aspect <= 0 or patch < 1:
        raise ValueError(f"size_for_tokens: need tokens >= 1, aspect > 0, patch >= 1; got {tokens}, {aspect}, {patch}")
    rows = max(1, round(math.sqrt(tokens / aspect)))
    cols = max(1, round(tokens / rows))
    return rows * patch, cols * patch


@dataclass(frozen=True)
class AugmentConfig:
    """Training augmentation.

    tokens: patch budget of the output (H*W/patch^2 ~ tokens); None keeps the size.
    patch: model patch size in pixels (output sides are multiples of it).
    aspect: output W/H; None keeps each sample's aspect.
    scale_range: extra zoom before the random crop, (lo, hi) with 1 <= lo <= hi.
    flip_prob: probability of a horizontal flip, in [0, 1].
    brightness, contrast, saturation: max relative jitter, in [0, 1).
    hue: max hue shift in turns (fraction of the colour wheel), in [0, 0.5].
    """

    tokens: int | None = 1000
    patch: int = 16
    aspect: float | None = None
    scale_range: tuple[float, float] = (1.0, 1.25)
    flip_prob: float = 0.5
    brightness: float = 0.2
    contrast: float = 0.2
    saturation: float = 0.2
    hue: float = 0.02

    def __post_init__(self):
        if self.tokens is not None and not 1 <= self.tokens <= 100_000:
            raise ValueError(f"AugmentConfig.tokens={self.tokens} outside [1, 100000] (or None)")
        if not 1 <= self.patch <= 64:
            raise ValueError(f"AugmentConfig.patch={self.patch} outside [1, 64]")
        if self.aspect is not None and not 0.1 <= self.aspect <= 10:
            raise ValueError(f"AugmentConfig.aspect={self.aspect} outside [0.1, 10] (or None)")
        lo, hi = self.scale_range
        if not 1.0 <= lo <= hi <= 4.0:
            raise ValueError(f"AugmentConfig.scale_range={self.scale_range} must satisfy 1 <= lo <= hi <= 4")
        if not 0.0 <= self.flip_prob <= 1.0:
            raise ValueError(f"AugmentConfig.flip_prob={self.flip_prob} outside [0, 1]")
        for name in ("brightness", "contrast", "saturation"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"AugmentConfig.{name}={getattr(self, name)} outside [0, 1)")
        if not 0.0 <= self.hue <= 0.5:
            raise ValueError(f"AugmentConfig.hue={self.hue} outside [0, 0.5]")


def _nearest(a: np.ndarray, h: int, w: int) -> np.ndarray:
    if a.dtype == bool:
        return cv2.resize(a.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST_EXACT).astype(bool)
    return cv2.resize(a, (w, h), interpolation=cv2.INTER_NEAREST_EXACT)


def resize_sample(s: Sample, height: int, width: int) -> Sample:
    """Resize every array of `s` to (height, width) and scale K to match."""
    h, w = s.rgb.shape[:2]
    sx, sy = width / w, height / h
    interp = cv2.INTER_AREA if sx * sy < 1 else cv2.INTER_LINEAR
    K = s.K.copy()
    K[0] *= sx
    K[1] *= sy
    return replace(
        s, rgb=cv2.resize(s.rgb, (width, height), interpolation=interp),
        depth=_nearest(s.depth, height, width), K=K,
        sensor_depth=None if s.sensor_depth is None else _nearest(s.sensor_depth, height, width),
        masks={k: _nearest(v, height, width) for k, v in s.masks.items()})


def crop_sample(s: Sample, y0: int, x0: int, height: int, width: int) -> Sample:
    """Crop rows y0:y0+height, cols x0:x0+width; shift the principal point."""
    h, w = s.rgb.shape[:2]
    if y0 < 0 or x0 < 0 or y0 + height > h or x0 + width > w:
        raise ValueError(f"crop ({y0}, {x0}, {height}, {width}) outside image {h}x{w}")
    sl = (slice(y0, y0 + height), slice(x0, x0 + width))
    K = s.K.copy()
    K[0, 2] -= x0
    K[1, 2] -= y0
    return replace(s, rgb=s.rgb[sl].copy(), depth=s.depth[sl].copy(), K=K,
                   sensor_depth=None if s.sensor_depth is None else s.sensor_depth[sl].copy(),
                   masks={k: v[sl].copy() for k, v in s.masks.items()})


def flip_sample(s: Sample) -> Sample:
    """Horizontal flip with K updated (cx -> W - cx, skew -> -skew)."""
    w = s.rgb.shape[1]
    K = s.K.copy()
    K[0, 2] = w - K[0, 2]
    K[0, 1] = -K[0, 1]
    return replace(s, rgb=s.rgb[:, ::-1].copy(), depth=s.depth[:, ::-1].copy(), K=K,
                   sensor_depth=None if s.sensor_depth is None else s.sensor_depth[:, ::-1].copy(),
                   masks={k: v[:, ::-1].copy() for k, v in s.masks.items()})


def color_jitter(rgb: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Random brightness, contrast, saturation and hue; uint8 (H, W, 3) in and out."""
    b, c, sat = (1.0 + rng.uniform(-m, m) for m in (cfg.brightness, cfg.contrast, cfg.saturation))
    hue = rng.uniform(-cfg.hue, cfg.hue)
    x = rgb.astype(np.float32) / 255.0 * b
    x = (x - x.mean()) * c + x.mean()
    grey = x @ np.array([0.299, 0.587, 0.114], np.float32)
    x = (x - grey[..., None]) * sat + grey[..., None]
    if hue != 0.0:
        hsv = cv2.cvtColor(np.clip(x, 0, 1), cv2.COLOR_RGB2HSV)  # float H in degrees
        hsv[..., 0] = np.mod(hsv[..., 0] + 360.0 * hue, 360.0)
        x = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    return np.clip(np.round(x * 255.0), 0, 255).astype(np.uint8)


def fit_to_tokens(s: Sample, cfg: AugmentConfig, rng: np.random.Generator | None = None) -> Sample:
    """Resize (zoomed by a random factor from cfg.scale_range if rng is given) and crop
    to the token-budget size; a centre crop without rng."""
    h, w = s.rgb.shape[:2]
    if cfg.tokens is None:
        return s
    out_h, out_w = size_for_tokens(cfg.tokens, cfg.aspect or w / h, cfg.patch)
    zoom = 1.0 if rng is None else rng.uniform(*cfg.scale_range)
    cover = max(out_h / h, out_w / w) * zoom  # smallest scale that covers the output
    rh, rw = max(out_h, round(h * cover)), max(out_w, round(w * cover))
    s = resize_sample(s, rh, rw)
    if rng is None:
        y0, x0 = (rh - out_h) // 2, (rw - out_w) // 2
    else:
        y0, x0 = int(rng.integers(0, rh - out_h + 1)), int(rng.integers(0, rw - out_w + 1))
    return crop_sample(s, y0, x0, out_h, out_w)


def augment(s: Sample, cfg: AugmentConfig, rng: np.random.Generator) -> Sample:
    """Token-budget resize + random crop, horizontal flip, colour jitter."""
    s = fit_to_tokens(s, cfg, rng)
    if rng.random() < cfg.flip_prob:
        s = flip_sample(s)
    return replace(s, rgb=color_jitter(s.rgb, cfg, rng))
