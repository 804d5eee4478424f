"""Torch-free inference: an exported OptiGeo ONNX file run by onnxruntime + numpy.

`OnnxDepthModel(path).infer(rgb, K)` takes the largest centred crop of the image with
the model's aspect, resizes it to the model's fixed input size (one scale for both
axes, as training's `optigeo.augment.fit_to_tokens` does: a squeezed frame is an image
no model was trained on, and a metric one reads the squeeze as distance), runs it and
makes the point map consistent with a pinhole camera: with K given, the z-shift that
best explains the predicted rays through K (moved and scaled to the model's input) is
solved for (1-D least squares), the shifted depth is resized back onto the crop and
points are re-projected from it with K; without K, focal and shift are recovered
together (`optigeo.geometry.recover_focal_shift`, principal point at the crop's centre).
Pixels outside the crop have no prediction (depth +inf, mask 0).
The scale stays what the model predicts: relative for "affine" models, metres for
"metric" ones (Prediction.output_type says which).

Imports: numpy, scipy, OpenCV, onnxruntime. Never torch.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from optigeo.geometry import depth_to_points, recover_focal_shift
from optigeo.intrinsics import check_intrinsics

INPUT_NAME = "image"
OUTPUTS = {"points": "[1, H, W, 3]", "depth": "[1, H, W]", "mask": "[1, H, W]"}
OUTPUT_TYPES = ("affine", "metric")


class Prediction(NamedTuple):
    """Model output at the input image resolution.

    points: (H, W, 3) float32 camera-frame points (+inf where depth <= 0); None when
        `infer(..., points=False)` skipped them.
    depth: (H, W) float32 z-depth (relative for "affine", metres for "metric").
    mask: (H, W) float32 probability of a valid surface.
    output_type: "affine" | "metric".  K: (3, 3) intrinsics used (given or recovered).
    """

    points: np.ndarray | None
    depth: np.ndarray
    mask: np.ndarray
    output_type: str
    K: np.ndarray


def _shape(arg) -> list:
    return [d if isinstance(d, int) else str(d) for d in arg.shape]


def solve_shift(points: np.ndarray, K: np.ndarray, valid: np.ndarray, max_points: int = 4096,
                iterations: int = 50) -> float:
    """z-shift d minimising sum ||(fx x/(z+d) + cx, fy y/(z+d) + cy) - (u, v)||^2 over valid pixels.

    points: (H, W, 3); K (3, 3) pixels; valid (H, W) bool. Returns 0.0 with < 16 valid pixels.
    A 1-D bounded Gauss-Newton solve (z + d > 0 on every point used), on at most
    `max_points` valid pixels (strided subsample).
    """
    h, w = valid.shape
    ok = valid & np.isfinite(points).all(-1)
    idx = np.flatnonzero(ok)
    if idx.size < 16:
        return 0.0
    idx = idx[:: max(1, idx.size // max_points)]
    p = points.reshape(-1, 3)[idx].astype(np.float64)
    a = np.concatenate([K[0, 0] * p[:, 0], K[1, 1] * p[:, 1]])      # f x, f y
    b = np.concatenate([idx % w + 0.5 - K[0, 2], idx // w + 0.5 - K[1, 2]])  # u - cx, v - cy (pixel centres)
    z = np.concatenate([p[:, 2], p[:, 2]])
    lo = -p[:, 2].min() + 1e-6 * (np.ptp(p[:, 2]) + 1e-6)
    d = max(0.0, lo)
    for _ in range(iterations):
        inv = 1.0 / (z + d)
        r, j = a * inv - b, -a * inv * inv
        new = max(lo, d - float(r @ j) / max(float(j @ j), 1e-300))
        converged = abs(new - d) <= 1e-12 * (1.0 + abs(d))
        d = new
        if converged:
            break
    return float(d)


def scale_intrinsics(K: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """K of the same camera after resizing the image by (sx, sy) (continuous pixel
    coordinates, u = col + 0.5 as `optigeo.geometry.pixel_grid`, scale with the image)."""
    return np.diag([sx, sy, 1.0]) @ np.asarray(K, dtype=np.float64)


class OnnxDepthModel:
    """An exported OptiGeo model (see `optigeo.export` for the file contract).

    Args:
        path: .onnx file. threads: onnxruntime intra-op threads (None = its default).
    Raises:
        FileNotFoundError: no such file. ValueError: the graph does not match the contract.
    """

    def __init__(self, path: str | os.PathLike, threads: int | None = None):
        import onnxruntime as ort

        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"ONNX model not found: {self.path}")
        opts = ort.SessionOptions()
        if threads is not None:
            if threads < 1:
                raise ValueError(f"threads={threads}: must be >= 1 (or None)")
            opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(self.path), opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types
            raise ValueError(f"{self.path}: onnxruntime cannot load it ({str(exc).splitlines()[0]})") from None
        self.height, self.width = self._validate()
        self._rays, self._rays_key = None, None  # unit rays of the last (frame size, K), see _points
        meta = self.session.get_modelmeta().custom_metadata_map
        self.metadata = dict(meta)
        self.output_type = meta.get("output_type", "affine")
        if self.output_type not in OUTPUT_TYPES:
            raise ValueError(f"{self.path}: metadata output_type {self.output_type!r} not one of {OUTPUT_TYPES}")
        self.name = meta.get("model_name", self.path.stem)

    def _validate(self) -> tuple[int, int]:
        ins = self.session.get_inputs()
        got = [(i.name, i.type, _shape(i)) for i in ins]
        expect = f"one input {INPUT_NAME!r} tensor(float) [1, 3, H, W] with fixed H, W"
        if (len(ins) != 1 or ins[0].name != INPUT_NAME or ins[0].type != "tensor(float)"
                or len(ins[0].shape) != 4 or not all(isinstance(d, int) for d in ins[0].shape)
                or ins[0].shape[:2] != [1, 3]):
            raise ValueError(f"{self.path}: expected {expect}; got inputs {got}")
        h, w = ins[0].shape[2:]
        outs = {o.name: o for o in self.session.get_outputs()}
        want = {"points": [1, h, w, 3], "depth": [1, h, w], "mask": [1, h, w]}
        for name, shape in want.items():
            o = outs.get(name)
            if o is None or o.type != "tensor(float)" or _shape(o) != shape:
                found = [(n, x.type, _shape(x)) for n, x in outs.items()]
                raise ValueError(f"{self.path}: expected outputs {OUTPUTS} (float32, H={h}, W={w}); got {found}")
        return h, w

    def _points(self, depth: np.ndarray, K: np.ndarray) -> np.ndarray:
        """depth_to_points in float32 with the unit rays of (size, K) kept between frames (a
        camera's K rarely changes; back-projecting at full size cost more than the network)."""
        key = (depth.shape, K.tobytes())
        if self._rays_key != key:
            self._rays = depth_to_points(np.ones(depth.shape), K).astype(np.float32)
            self._rays_key = key
        valid = np.isfinite(depth) & (depth > 0)
        return np.where(valid[..., None], depth[..., None] * self._rays, np.float32(np.inf))

    def run(self, image: np.ndarray) -> dict[str, np.ndarray]:
        """Raw graph outputs for a (1, 3, h, w) float32 input in [0, 1]."""
        res = self.session.run(list(OUTPUTS), {INPUT_NAME: np.ascontiguousarray(image, np.float32)})
        return dict(zip(OUTPUTS, res))

    def crop_box(self, height: int, width: int) -> tuple[int, int, int, int]:
        """(y0, x0, h, w): the largest centred crop of a height x width frame with the model's aspect."""
        if width * self.height > height * self.width:  # wider than the model: crop columns
            h, w = height, min(width, max(1, round(height * self.width / self.height)))
        else:
            h, w = min(height, max(1, round(width * self.height / self.width))), width
        return (height - h) // 2, (width - w) // 2, h, w

    def infer(self, rgb: np.ndarray, K: np.ndarray | None = None, points: bool = True) -> Prediction:
        """rgb (H, W, 3) uint8; K (3, 3) pixels at that resolution or None -> Prediction.

        points=False leaves Prediction.points None: a depth consumer (the costmap's depth
        sources, eval, rehab) skips the full-resolution point map."""
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"infer: rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
        H, W = rgb.shape[:2]
        y0, x0, h, w = self.crop_box(H, W)
        crop = rgb[y0:y0 + h, x0:x0 + w]
        down = self.height * self.width < h * w
        x = cv2.resize(crop, (self.width, self.height), interpolation=cv2.INTER_AREA if down else cv2.INTER_LINEAR)
        out = self.run(x.astype(np.float32).transpose(2, 0, 1)[None] / 255.0)
        pts_m, prob_m = out["points"][0], out["mask"][0]
        prob_c = cv2.resize(prob_m, (w, h), interpolation=cv2.INTER_LINEAR)
        if K is None:  # focal and shift together, on the crop's pixel grid (square pixels)
            pts = cv2.resize(pts_m, (w, h), interpolation=cv2.INTER_LINEAR)
            valid = prob_c > 0.5
            f, shift = recover_focal_shift(pts, valid if valid.any() else np.ones_like(valid))
            K = np.array([[f, 0.0, x0 + w / 2.0], [0.0, f, y0 + h / 2.0], [0.0, 0.0, 1.0]])
            depth_c = pts[..., 2] + shift
        else:  # the shift at the model's resolution (K moved to the crop and scaled), then depth resized
            K = check_intrinsics(K, "infer")
            K_crop = K.copy()
            K_crop[0, 2] -= x0
            K_crop[1, 2] -= y0
            valid_m = prob_m > 0.5
            shift = solve_shift(pts_m, scale_intrinsics(K_crop, self.width / w, self.height / h),
                                valid_m if valid_m.any() else np.ones_like(valid_m))
            depth_c = cv2.resize(pts_m[..., 2] + np.float32(shift), (w, h), interpolation=cv2.INTER_LINEAR)
        depth = np.full((H, W), np.inf, np.float32)
        depth[y0:y0 + h, x0:x0 + w] = np.where(depth_c > 0, depth_c, np.inf)
        prob = np.zeros((H, W), np.float32)
        prob[y0:y0 + h, x0:x0 + w] = prob_c
        return Prediction(self._points(depth, K) if points else None, depth, prob, self.output_type, K)
