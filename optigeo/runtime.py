"""Torch-free inference: an exported OptiGeo ONNX file run by onnxruntime + numpy.

`OnnxDepthModel(path).infer(rgb, K)` resizes the image to the model's fixed input
size, runs it, resizes the outputs back and makes the point map consistent with a
pinhole camera: with K given, the z-shift that best explains the predicted rays
through K is solved for (1-D least squares) and points are re-projected from the
shifted depth with K; without K, focal and shift are recovered together
(`optigeo.geometry.recover_focal_shift`, principal point at the image centre).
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
from scipy.optimize import least_squares

from optigeo.geometry import depth_to_points, pixel_grid, recover_focal_shift
from optigeo.intrinsics import check_intrinsics

INPUT_NAME = "image"
OUTPUTS = {"points": "[1, H, W, 3]", "depth": "[1, H, W]", "mask": "[1, H, W]"}
OUTPUT_TYPES = ("affine", "metric")


class Prediction(NamedTuple):
    """Model output at the input image resolution.

    points: (H, W, 3) float32 camera-frame points (+inf where depth <= 0).
    depth: (H, W) float32 z-depth (relative for "affine", metres for "metric").
    mask: (H, W) float32 probability of a valid surface.
    output_type: "affine" | "metric".  K: (3, 3) intrinsics used (given or recovered).
    """

    points: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    output_type: str
    K: np.ndarray


def _shape(arg) -> list:
    return [d if isinstance(d, int) else str(d) for d in arg.shape]


def solve_shift(points: np.ndarray, K: np.ndarray, valid: np.ndarray, max_points: int = 4096) -> float:
    """z-shift d minimising sum ||(fx x/(z+d) + cx, fy y/(z+d) + cy) - (u, v)||^2 over valid pixels.

    points: (H, W, 3); K (3, 3) pixels; valid (H, W) bool. Returns 0.0 with < 16 valid pixels.
    """
    h, w = valid.shape
    uu, vv = pixel_grid(h, w)
    ok = valid & np.isfinite(points).all(-1)
    idx = np.flatnonzero(ok)
    if idx.size < 16:
        return 0.0
    idx = idx[:: max(1, idx.size // max_points)]
    p = points.reshape(-1, 3)[idx].astype(np.float64)
    du, dv = uu.ravel()[idx] - K[0, 2], vv.ravel()[idx] - K[1, 2]
    lo = -p[:, 2].min() + 1e-6 * (np.ptp(p[:, 2]) + 1e-6)

    def residual(x):
        z = p[:, 2] + x[0]
        return np.concatenate([K[0, 0] * p[:, 0] / z - du, K[1, 1] * p[:, 1] / z - dv])

    sol = least_squares(residual, x0=[max(0.0, lo)], bounds=([lo], [np.inf]))
    return float(sol.x[0])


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

    def run(self, image: np.ndarray) -> dict[str, np.ndarray]:
        """Raw graph outputs for a (1, 3, h, w) float32 input in [0, 1]."""
        res = self.session.run(list(OUTPUTS), {INPUT_NAME: np.ascontiguousarray(image, np.float32)})
        return dict(zip(OUTPUTS, res))

    def infer(self, rgb: np.ndarray, K: np.ndarray | None = None) -> Prediction:
        """rgb (H, W, 3) uint8; K (3, 3) pixels at that resolution or None -> Prediction."""
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"infer: rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
        h, w = rgb.shape[:2]
        down = self.height * self.width < h * w
        x = cv2.resize(rgb, (self.width, self.height), interpolation=cv2.INTER_AREA if down else cv2.INTER_LINEAR)
        out = self.run(x.astype(np.float32).transpose(2, 0, 1)[None] / 255.0)
        pts = cv2.resize(out["points"][0], (w, h), interpolation=cv2.INTER_LINEAR)
        prob = cv2.resize(out["mask"][0], (w, h), interpolation=cv2.INTER_LINEAR)
        valid = prob > 0.5
        if not valid.any():
            valid = np.ones_like(valid)
        if K is None:
            f, shift = recover_focal_shift(pts, valid)
            K = np.array([[f, 0.0, w / 2.0], [0.0, f, h / 2.0], [0.0, 0.0, 1.0]])
        else:
            K = check_intrinsics(K, "infer")
            shift = solve_shift(pts, K, valid)
        depth = (pts[..., 2] + shift).astype(np.float32)
        depth = np.where(depth > 0, depth, np.inf).astype(np.float32)
        points = depth_to_points(depth, K).astype(np.float32)
        return Prediction(points, depth, prob.astype(np.float32), self.output_type, K)
