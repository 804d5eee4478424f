"""Depth sources: what the costmap is fed. Each maps an `Obs` to metric depth
(H, W) float32 metres with 0.0 = unknown.

Specs (`parse_model_spec`, the one parser of model specs; `optigeo eval --model`
uses it too):
  "sensor"                    the simulated/real sensor's depth as is
  "oracle"                    ground truth (+inf / non-finite -> 0)
  "oracle:scale=<s>"          ground truth times s: a model whose metric scale is off by s
                              (what scale error the stack tolerates; s in [0.1, 10])
  "student"                   the shipped student, models/optigeo-student.onnx
  "student:<model.onnx>"      an OptiGeo ONNX model via optigeo.runtime.OnnxDepthModel
  "student-aligned[:<model.onnx>]"  the same, its output aligned to the sensor even when
                              metric (the affine students' way; a study row for metric ones)
  "custom:<model.onnx>"       any ONNX model via the same runtime (a bare "<model.onnx>" too)
  "custom:<module>:<callable>"  a Python callable, contract:
        fn(rgb: uint8 (H, W, 3), K: float (3, 3)) -> depth
      where depth is a float32 (H, W) array of metric depth in metres (0 or
      non-finite = unknown), or a dict {"depth": float32 (H, W), "output": kind}
      with kind in OUTPUT_KINDS.
Non-metric outputs are made metric per frame by `optigeo.alignment.trimmed_scale_shift`
against the sensor's valid pixels (glass pixels that leak are trimmed as outliers);
with too few valid pixels the last scale/shift is reused (none yet -> all unknown).
"affine" fits depth ~ a * pred + b; "disparity" fits 1/depth ~ a * pred + b.

A model source whose output on a frame is mostly invalid (fewer than
MIN_VALID_FRACTION of the pixels finite, and > 0 for metric output) is broken, not
blind: it raises `DepthSourceError` naming the source and the reason, and the
study files the trial as an error of the source, never as a robot collision.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from optigeo.atomic import file_sha256
from planners.types import Obs

OUTPUT_KINDS = ("metric", "affine", "disparity")
# A model frame with fewer valid pixels than this is an error of the source. The shipped
# student leaves every pixel of a study frame valid (612 frames of 6 trials checked); a
# dead or diverged model (NaN, inf, all negative) leaves ~0%.
MIN_VALID_FRACTION = 0.10
REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_STUDENT = "models/optigeo-student.onnx"  # the shipped student, relative to the repository


class DepthSourceError(ValueError):
    """A depth source that cannot give depth on a frame (its output breaks the contract or
    is mostly invalid). `source` names it, `reason` says why."""

    def __init__(self, source: str, reason: str) -> None:
        super().__init__(f"depth source {source}: {reason}")
        self.source, self.reason = source, reason


@dataclass(frozen=True)
class ModelSpec:
    """A parsed depth-source / model spec.

    name: the source's name (sensor, oracle, student, custom).
    kind: sensor | oracle | onnx | checkpoint | callable.
    target: the model file (onnx, checkpoint) or "module:callable"; "" otherwise.
    """

    name: str
    kind: str
    target: str = ""
    text: str = ""  # the spec as given (errors name it)


SPEC_FORMS = ("sensor", "oracle", "oracle:scale=S", "student[:MODEL.onnx]", "student-aligned[:MODEL.onnx]",
              "custom:MODEL.onnx", "custom:MODULE:CALLABLE", "MODEL.onnx", "CHECKPOINT.pt")
ALIGNED_STUDENT = "student-aligned"  # aligns even a metric output to the sensor


def default_student() -> str:
    """The shipped student's path: models/optigeo-student.onnx from the working folder when
    it is there, else from the repository."""
    return DEFAULT_STUDENT if os.path.isfile(DEFAULT_STUDENT) else str(REPO_ROOT / DEFAULT_STUDENT)


def _model_file(path: str, name: str, spec: str) -> ModelSpec:
    if path.endswith(".onnx"):
        return ModelSpec(name, "onnx", path)
    if path.endswith((".pt", ".pth")):
        return ModelSpec(name, "checkpoint", path)
    raise ValueError(f"model {spec!r}: expected a .onnx file or a .pt checkpoint")


def parse_model_spec(spec: str) -> ModelSpec:
    """Parse a spec (forms in SPEC_FORMS); ValueError naming the spec and the valid forms.

    Files are not opened here (see `make_depth_source`).
    """
    return replace(_parse(str(spec).strip()), text=str(spec).strip())


def _parse(text: str) -> ModelSpec:
    name, sep, arg = text.partition(":")
    if name == "oracle" and sep:
        return ModelSpec(name, name, _oracle_scale(arg, text))
    if name in ("sensor", "oracle"):
        if sep:
            raise ValueError(f"depth source {name!r} takes no argument, got {text!r}")
        return ModelSpec(name, name)
    if name in ("student", ALIGNED_STUDENT):
        m = _model_file(arg or default_student(), name, text)
        if m.kind != "onnx":
            raise ValueError(f"depth source {text!r}: the student runs as ONNX; export a checkpoint with "
                             "`optigeo export CKPT --out M.onnx`")
        return m
    if name == "custom":
        if not arg:
            raise ValueError("depth source 'custom' needs an argument: 'custom:<model.onnx>' or "
                             "'custom:<module>:<callable>'")
        if arg.endswith((".onnx", ".pt", ".pth")):
            return _model_file(arg, "custom", text)
        module, colon, attr = arg.partition(":")
        if not colon or not module or not attr:
            raise ValueError(f"custom depth source {arg!r}: expected a path ending in .onnx or 'module:callable'")
        return ModelSpec("custom", "callable", arg)
    if text.endswith((".onnx", ".pt", ".pth")):
        return _model_file(text, "custom", text)
    raise ValueError(f"depth source {name!r} is unknown; valid: {', '.join(SPEC_FORMS)}")


def _oracle_scale(arg: str, text: str) -> str:
    key, eq, value = arg.partition("=")
    try:
        scale = float(value) if key == "scale" and eq else None
    except ValueError:
        scale = None
    if scale is None or not 0.1 <= scale <= 10.0:
        raise ValueError(f"depth source {text!r}: expected 'oracle:scale=S' with S a number in [0.1, 10]")
    return repr(scale)


def _module_file(module: str, target: str) -> str:
    """The source file a fresh process would import for `module` (sys.path, not sys.modules:
    the trials run in fresh worker processes). ValueError when there is none."""
    from importlib.machinery import PathFinder

    parent, _, leaf = module.rpartition(".")
    try:
        path = None
        if parent:
            spec = importlib.util.find_spec(parent)
            path = None if spec is None else spec.submodule_search_locations
        found = PathFinder.find_spec(leaf if parent else module, path)
    except Exception as exc:  # a parent package that fails to import
        raise ValueError(f"custom depth source {target!r}: cannot find module {module!r} "
                         f"({type(exc).__name__}: {exc})") from None
    if found is None or not found.origin or not os.path.isfile(found.origin):
        raise ValueError(f"custom depth source {target!r}: module {module!r} has no source file to identify")
    return found.origin


def source_identity(spec: str) -> dict:
    """What a model source's results depend on besides the code: the kind and the SHA-256
    of the model file, or of the custom module's source file. {} for sensor and oracle
    (the sensor's identity is its preset and overrides, which the caller knows).

    Raises ValueError for a missing file or a module that cannot be found.
    """
    m = parse_model_spec(spec)
    if m.kind in ("sensor", "oracle"):
        return {}
    if m.kind == "callable":
        origin = _module_file(m.target.partition(":")[0], m.target)
        return {"kind": "callable", "module_file": os.path.basename(origin), "sha256": file_sha256(origin)}
    if not os.path.isfile(m.target):
        raise ValueError(f"{m.name} depth source: model file {m.target!r} does not exist")
    return {"kind": m.kind, "sha256": file_sha256(m.target)}


class DepthSource(Protocol):
    """name: spec name; output: what the underlying model predicts (see OUTPUT_KINDS);
    calling it returns metric depth (H, W) float32, 0 = unknown. reads_sensor: whether it
    reads obs.sensor_depth (when not, the loop skips the sensor model: 7-10 ms a frame for
    the parametric D435 by `optigeo bench sim`, seconds for d435-pbr); a source without it
    is taken to read it."""

    name: str
    output: str
    reads_sensor: bool

    def __call__(self, obs: Obs) -> np.ndarray: ...


def check_valid_fraction(pred: np.ndarray, kind: str, source: str) -> None:
    """Raise DepthSourceError when fewer than MIN_VALID_FRACTION of `pred`'s pixels are
    valid: finite, and > 0 for metric depth (affine / disparity may be <= 0 before alignment)."""
    pred = np.asarray(pred)
    finite = np.isfinite(pred)
    valid = finite & (pred > 0) if kind == "metric" else finite
    frac = float(valid.mean()) if valid.size else 0.0
    if frac >= MIN_VALID_FRACTION:
        return
    n = max(1, pred.size)
    nan, inf = np.isnan(pred).sum() / n, np.isinf(pred).sum() / n
    nonpos = (finite & (pred <= 0)).sum() / n
    raise DepthSourceError(source, f"only {frac:.1%} of the {kind} output is valid (NaN {nan:.1%}, inf {inf:.1%}, "
                                   f"<= 0 {nonpos:.1%}); a frame needs at least {MIN_VALID_FRACTION:.0%}")


def _unknown_to_zero(depth: np.ndarray) -> np.ndarray:
    d = np.asarray(depth, dtype=np.float32).copy()
    d[~np.isfinite(d) | (d < 0)] = 0.0
    return d


class SensorDepth:
    """The depth sensor's output (0 = no return), copied."""

    name, output, reads_sensor = "sensor", "metric", True

    def __call__(self, obs: Obs) -> np.ndarray:
        if obs.sensor_depth is None:
            raise ValueError("sensor depth source: obs.sensor_depth is None (no depth sensor in this run)")
        return _unknown_to_zero(obs.sensor_depth)


class OracleDepth:
    """Ground-truth depth with +inf (no surface) mapped to 0, times `scale` (1 = the truth)."""

    name, output, reads_sensor = "oracle", "metric", False

    def __init__(self, scale: float = 1.0) -> None:
        self.scale = np.float32(scale)

    def __call__(self, obs: Obs) -> np.ndarray:
        if obs.gt_depth is None:
            raise ValueError("oracle depth source: obs.gt_depth is None (ground truth not rendered)")
        depth = _unknown_to_zero(obs.gt_depth)
        return depth if self.scale == 1 else depth * self.scale


class AlignedDepth:
    """Wraps a predictor fn(rgb, K) -> (depth, output kind); aligns non-metric output (and
    metric output too with align_metric).

    tau: trimming fraction of the residual-trimmed fit; min_valid: fewest valid sensor
    pixels to fit a new scale/shift. A predictor with an `output_kind` attribute says
    what it returns before its first frame (an ONNX model's metadata does).
    """

    def __init__(self, name: str, predict: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, str]],
                 tau: float = 0.1, min_valid: int = 200, align_metric: bool = False) -> None:
        if not 0.0 <= tau < 1.0:
            raise ValueError(f"tau: {tau} is outside the allowed range [0, 1)")
        self.name, self._predict, self.tau, self.min_valid = name, predict, tau, int(min_valid)
        self.align_metric = align_metric  # fit metric output to the sensor too, as if affine
        self.output = "unknown"  # known after the first frame
        self.scale_shift: tuple[float, float] | None = None
        self.reads_sensor = align_metric or getattr(predict, "output_kind", None) != "metric"

    def __call__(self, obs: Obs) -> np.ndarray:
        if obs.rgb is None:
            raise ValueError(f"{self.name} depth source: obs.rgb is None")
        pred, kind = self._predict(obs.rgb, obs.K)  # the predictor checks its own output's validity
        self.output = kind
        if kind == "metric":
            if not self.align_metric:
                return _unknown_to_zero(pred)
            kind = "affine"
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
    """Validate a callable's result against the contract; (depth, kind). DepthSourceError otherwise."""
    kind = "metric"
    if isinstance(value, dict):
        if "depth" not in value:
            raise DepthSourceError(where, f"returned a dict without a 'depth' key (keys: {sorted(value)})")
        kind = value.get("output", "metric")
        if kind not in OUTPUT_KINDS:
            raise DepthSourceError(where, f"output {kind!r} is not one of {OUTPUT_KINDS}")
        value = value["depth"]
    if not isinstance(value, np.ndarray):
        raise DepthSourceError(where, f"expected a float32 (H, W) numpy array or a dict, got {type(value).__name__}")
    if value.shape != rgb.shape[:2]:
        raise DepthSourceError(where, f"depth shape {value.shape} does not match the image {rgb.shape[:2]}")
    if value.dtype != np.float32:
        raise DepthSourceError(where, f"depth dtype {value.dtype}, expected float32 (use .astype(np.float32))")
    return value, kind


def callable_predictor(target: str) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, str]]:
    """predict(rgb, K) -> (depth, kind) of a user callable 'module:callable' (contract above).

    Raises ValueError when the module cannot be imported or raises while importing (one
    line naming it), or has no such callable. The callable raising, or breaking the
    contract, raises DepthSourceError on that frame.
    """
    module_name, _, attr = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"custom depth source {target!r}: cannot import module {module_name!r} ({exc})") from None
    except (Exception, SystemExit) as exc:  # the user's module raised while importing
        raise ValueError(f"custom depth source {target!r}: importing module {module_name!r} raised "
                         f"{type(exc).__name__}: {exc}") from None
    fn = getattr(module, attr, None)
    if not callable(fn):
        raise ValueError(f"custom depth source: {module_name!r} has no callable {attr!r}")
    where = f"custom:{target}"

    def predict(rgb: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, str]:
        try:
            value = fn(rgb, K)
        except Exception as exc:
            raise DepthSourceError(where, f"the callable raised {type(exc).__name__}: {exc}") from exc
        depth, kind = _check_output(value, rgb, where)
        check_valid_fraction(depth, kind, where)
        return depth, kind
    return predict


def _onnx_predictor(path: str, who: str, spec: str) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, str]]:
    """predict(rgb, K) -> (depth with the model's mask applied as NaN, kind); `who` names the
    source in setup errors, `spec` (as the user gave it) in per-frame ones."""
    if not os.path.isfile(path):
        raise ValueError(f"{who} depth source: model file {path!r} does not exist")
    from optigeo.runtime import OnnxDepthModel  # lazy: onnxruntime only when used

    # one intra-op thread: bit-identical results on any machine, and no oversubscription
    # when trials run in parallel processes
    model = OnnxDepthModel(path, threads=1)

    kind = "affine" if model.output_type in ("affine", "scale_invariant", "affine_invariant") else model.output_type
    if kind not in OUTPUT_KINDS:
        raise ValueError(f"{who} depth source: model output_type {model.output_type!r} is not one of {OUTPUT_KINDS}")

    def predict(rgb: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, str]:
        p = model.infer(rgb, K, points=False)
        y0, x0, h, w = model.crop_box(*rgb.shape[:2])
        depth = np.asarray(p.depth, dtype=np.float32)
        # the numbers must be sound where the model predicts; its own mask saying "no surface"
        # everywhere (a textureless frame a hand's width from a wall) is an answer, not a fault
        check_valid_fraction(depth[y0:y0 + h, x0:x0 + w], kind, spec)
        mask = np.asarray(p.mask)
        valid = mask > 0.5 if mask.dtype.kind == "f" else mask.astype(bool)
        return np.where(valid, depth, np.nan).astype(np.float32), kind
    predict.output_kind = kind
    return predict


# ModelSpec.kind -> factory(spec, tau, min_valid) of the source
def _aligned(m: ModelSpec, tau: float, min_valid: int) -> DepthSource:
    predict = _onnx_predictor(m.target, m.name, m.text) if m.kind == "onnx" else callable_predictor(m.target)
    return AlignedDepth(m.name, predict, tau, min_valid, align_metric=m.name == ALIGNED_STUDENT)


def _checkpoint(m: ModelSpec, tau: float, min_valid: int) -> DepthSource:
    raise ValueError(f"depth source {m.target!r}: a .pt checkpoint needs torch and cannot run in the loop; "
                     "export it with `optigeo export CKPT --out M.onnx`")


SOURCES: dict[str, Callable[[ModelSpec, float, int], DepthSource]] = {
    "sensor": lambda m, tau, mv: SensorDepth(),
    "oracle": lambda m, tau, mv: OracleDepth(float(m.target or 1.0)),
    "onnx": _aligned,
    "callable": _aligned,
    "checkpoint": _checkpoint,
}


def make_depth_source(spec: str, tau: float = 0.1, min_valid: int = 200) -> DepthSource:
    """Build a depth source from a spec (see the module docstring).

    Raises ValueError for an unknown name, a missing model file, an unimportable
    callable; a callable whose output breaks the contract raises DepthSourceError on
    the first call.
    """
    m = parse_model_spec(spec)
    return SOURCES[m.kind](m, tau, min_valid)
