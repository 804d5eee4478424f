"""Depth sources: what the costmap is fed. Each maps an `Obs` to metric depth
(H, W) float32 metres with 0.0 = unknown.

Specs for `make_depth_source`:
  "sensor"                    the simulated/real sensor's depth as is
  "oracle"                    ground truth (+inf / non-finite -> 0)
  "student:<model.onnx>"      an OptiGeo ONNX model via optigeo.runtime.OnnxDepthModel
  "custom:<model.onnx>"       any ONNX model via the same runtime
  "custom:<module>:<callable>"  a Python callable, contract:
        fn(rgb: uint8 (H, W, 3), K: float (3, 3)) -> depth
      where depth is a float32 (H, W) array of metric depth in metres (0 or
      non-finite = unknown), or a dict {"depth": float32 (H, W), "output": kind}
      with kind in OUTPUT_KINDS.
Non-metric outputs are made metric per frame by `optigeo.alignment.trimmed_scale_shift`
against the sensor's valid pixels (glass pixels that leak are trimmed as outliers);
with too few valid pixels the last scale/shift is reused (none yet -> all unknown).
"affine" fits depth ~ a * pred + b; "disparity" fits 1/depth ~ a * pred + b.
"""

from __future__ import annotations

import importlib
import os
from typing import Callable, Protocol

import numpy as np

from planners.types import Obs

OUTPUT_KINDS = ("metric", "affine", "disparity")


class DepthSource(Protocol):
    """name: spec name; output: what the underlying model predicts (see OUTPUT_KINDS);
    calling it returns metric depth (H, W) float32, 0 = unknown."""

    name: str
    output: str

    def __call__(self, obs: Obs) -> np.ndarray: ...


def _unknown_to_zero(depth: np.ndarray) -> np.ndarray:
    d = np.asarray(depth, dtype=np.float32).copy()
    d[~np.isfinite(d) | (d < 0)] = 0.0
    return d


class SensorDepth:
    """The depth sensor's output (0 = no return), copied."""

    name, output = "sensor", "metric"

    def __call__(self, obs: Obs) -> np.ndarray:
        if obs.sensor_depth is None:
            raise ValueError("sensor depth source: obs.sensor_depth is None (no depth sensor in this run)")
        return _unknown_to_zero(obs.sensor_depth)


class OracleDepth:
    """Ground-truth depth with +inf (no surface) mapped to 0."""

    name, output = "oracle", "metric"

    def __call__(self, obs: Obs) -> np.ndarray:
        if obs.gt_depth is None:
            raise ValueError("oracle depth source: obs.gt_depth is None (ground truth not rendered)")
        return _unknown_to_zero(obs.gt_depth)


class AlignedDepth:
    """Wraps a predictor fn(rgb, K) -> (depth, output kind); aligns non-metric output.

    tau: trimming fraction of the residual-trimmed fit; min_valid: fewest valid sensor
    pixels to fit a new scale/shift.
    """

    def __init__(self, name: str, predict: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, str]],
                 tau: float = 0.1, min_valid: int = 200) -> None:
        if not 0.0 <= tau < 1.0:
            raise ValueError(f"tau: {tau} is outside the allowed range [0, 1)")
        self.name, self._predict, self.tau, self.min_valid = name, predict, tau, int(min_valid)
        self.output = "unknown"  # known after the first frame
        self.scale_shift: tuple[float, float] | None = None

    def __call__(self, obs: Obs) -> np.ndarray:
        if obs.rgb is None:
            raise ValueError(f"{self.name} depth source: obs.rgb is None")
        pred, kind = self._predict(obs.rgb, obs.K)
        self.output = kind
        if kind == "metric":
            return _unknown_to_zero(pred)
        from optigeo.alignment import trimmed_scale_shift

        pred = np.asarray(pred, dtype=np.float64)
        if obs.sensor_depth is None:
            raise ValueError(f"{self.name} depth source: output {kind!r} needs obs.sensor_depth to align")
        sensor = np.asarray(obs.sensor_depth, dtype=np.float64)
        valid = np.isfinite(sensor) & (sensor > 0) & np.isfinite(pred)
        target = sensor if kind == "affine" else np.where(valid, 1.0 / np.where(valid, sensor, 1.0), np.nan)
        if valid.sum() >= self.min_valid:
            try:
                self.scale_shift = trimmed_scale_shift(pred, target, valid, self.tau)
            except ValueError:
                pass  # degenerate frame (e.g. constant prediction): keep the last fit
        if self.scale_shift is None:
            return np.zeros(pred.shape, dtype=np.float32)
        a, b = self.scale_shift
        out = a * pred + b
        if kind == "disparity":
            with np.errstate(divide="ignore"):
                out = np.where(out > 0, 1.0 / out, 0.0)
        return _unknown_to_zero(out)


def _check_output(value, rgb: np.ndarray, where: str) -> tuple[np.ndarray, str]:
    """Validate a callable's result against the contract; (depth, kind)."""
    kind = "metric"
    if isinstance(value, dict):
        if "depth" not in value:
            raise ValueError(f"{where}: returned a dict without a 'depth' key (keys: {sorted(value)})")
        kind = value.get("output", "metric")
        if kind not in OUTPUT_KINDS:
            raise ValueError(f"{where}: output {kind!r} is not one of {OUTPUT_KINDS}")
        value = value["depth"]
    if not isinstance(value, np.ndarray):
        raise ValueError(f"{where}: expected a float32 (H, W) numpy array or a dict, got {type(value).__name__}")
    if value.shape != rgb.shape[:2]:
        raise ValueError(f"{where}: depth shape {value.shape} does not match the image {rgb.shape[:2]}")
    if value.dtype != np.float32:
        raise ValueError(f"{where}: depth dtype {value.dtype}, expected float32 (use .astype(np.float32))")
    return value, kind


def _callable_predictor(target: str) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, str]]:
    module_name, _, attr = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"custom depth source: cannot import module {module_name!r} ({exc})") from exc
    fn = getattr(module, attr, None)
    if not callable(fn):
        raise ValueError(f"custom depth source: {module_name!r} has no callable {attr!r}")

    def predict(rgb: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, str]:
        return _check_output(fn(rgb, K), rgb, f"custom depth source {target!r}")
    return predict


def _onnx_predictor(path: str, who: str) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, str]]:
    if not os.path.isfile(path):
        raise ValueError(f"{who} depth source: model file {path!r} does not exist")
    from optigeo.runtime import OnnxDepthModel  # lazy: onnxruntime only when used

    # one intra-op thread: bit-identical results on any machine, and no oversubscription
    # when trials run in parallel processes
    model = OnnxDepthModel(path, threads=1)

    def predict(rgb: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, str]:
        p = model.infer(rgb, K)
        depth = np.asarray(p.depth, dtype=np.float32)
        if getattr(p, "mask", None) is not None:  # float probability (optigeo.runtime) or bool
            mask = np.asarray(p.mask)
            valid = mask > 0.5 if mask.dtype.kind == "f" else mask.astype(bool)
            depth = np.where(valid, depth, np.nan).astype(np.float32)
        kind = "affine" if p.output_type in ("affine", "scale_invariant", "affine_invariant") else p.output_type
        if kind not in OUTPUT_KINDS:
            raise ValueError(f"{who} depth source: model output_type {p.output_type!r} is not one of {OUTPUT_KINDS}")
        return depth, kind
    return predict


def _need(arg: str, name: str, form: str) -> str:
    if not arg:
        raise ValueError(f"depth source {name!r} needs an argument: {form}")
    return arg


def _student(arg: str, tau: float, min_valid: int) -> DepthSource:
    path = _need(arg, "student", "'student:<model.onnx>'")
    return AlignedDepth("student", _onnx_predictor(path, "student"), tau, min_valid)


def _custom(arg: str, tau: float, min_valid: int) -> DepthSource:
    arg = _need(arg, "custom", "'custom:<model.onnx>' or 'custom:<module>:<callable>'")
    if arg.endswith(".onnx"):
        return AlignedDepth("custom", _onnx_predictor(arg, "custom"), tau, min_valid)
    if ":" not in arg:
        raise ValueError(f"custom depth source {arg!r}: expected a path ending in .onnx or 'module:callable'")
    return AlignedDepth("custom", _callable_predictor(arg), tau, min_valid)


SOURCES: dict[str, Callable[[str, float, int], DepthSource]] = {
    "sensor": lambda arg, tau, mv: SensorDepth(),
    "oracle": lambda arg, tau, mv: OracleDepth(),
    "student": _student,
    "custom": _custom,
}


def make_depth_source(spec: str, tau: float = 0.1, min_valid: int = 200) -> DepthSource:
    """Build a depth source from a spec (see the module docstring).

    Raises ValueError for an unknown name, a missing model file, an unimportable
    callable; a callable whose output breaks the contract raises on the first call.
    """
    name, _, arg = str(spec).partition(":")
    if name not in SOURCES:
        raise ValueError(f"depth source {name!r} is unknown; valid: {sorted(SOURCES)}")
    if name in ("sensor", "oracle") and arg:
        raise ValueError(f"depth source {name!r} takes no argument, got {arg!r}")
    return SOURCES[name](arg, tau, min_valid)
