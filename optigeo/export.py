"""ONNX export of a point-map model, verified against torch with onnxruntime.

The exported graph (contract read by `optigeo.runtime.OnnxDepthModel`):
    input   image  float32 [1, 3, H, W] RGB in [0, 1]   (H, W fixed at export)
    outputs points float32 [1, H, W, 3]  relative point map, OpenCV axes
            depth  float32 [1, H, W]     points z
            mask   float32 [1, H, W]     sigmoid probability of a valid surface
    metadata_props: optigeo_format, model_name, output_type (affine|metric),
            input_height, input_width, patch_size, weights (fp32|fp16)

With `weights="fp16"` the weights are stored as float16 and cast to float32 in the
graph (onnxruntime folds the casts when it loads the model): half the file, the same
fp32 arithmetic, and the verification against torch still decides whether it is written.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from optigeo.atomic import atomic_path
from optigeo.augment import size_for_tokens

FORMAT_VERSION = "1"
INPUT_NAME = "image"
OUTPUT_NAMES = ("points", "depth", "mask")
WEIGHT_TYPES = ("fp32", "fp16")


class ExportVerificationError(ValueError):
    """onnxruntime and torch disagree on the exported model."""


@dataclass(frozen=True)
class ExportConfig:
    """tokens: patch budget of the fixed input size, in [4, 20000].
    aspect: input W/H, in [0.2, 5] (1.767 = D435 848x480).
    opset: ONNX opset, in [14, 23]. rtol: allowed max |depth diff| / depth range, in (0, 0.1];
    None = 1e-3 for fp32 weights, 5e-3 for fp16 ones (their rounding alone moves depth ~1e-3).
    weights: storage type of the weights, one of WEIGHT_TYPES.
    """

    tokens: int = 1000
    aspect: float = 1.767
    opset: int = 17
    rtol: float | None = None
    weights: str = "fp32"

    def __post_init__(self):
        if self.weights not in WEIGHT_TYPES:
            raise ValueError(f"ExportConfig.weights={self.weights!r}: expected one of {WEIGHT_TYPES}")
        if not 4 <= self.tokens <= 20000:
            raise ValueError(f"ExportConfig.tokens={self.tokens} outside [4, 20000]")
        if not 0.2 <= self.aspect <= 5.0:
            raise ValueError(f"ExportConfig.aspect={self.aspect} outside [0.2, 5]")
        if not 14 <= self.opset <= 23:
            raise ValueError(f"ExportConfig.opset={self.opset} outside [14, 23]")
        if self.rtol is None:
            object.__setattr__(self, "rtol", 5e-3 if self.weights == "fp16" else 1e-3)
        if not 0.0 < self.rtol <= 0.1:
            raise ValueError(f"ExportConfig.rtol={self.rtol} outside (0, 0.1]")


def fp16_weights(proto) -> None:
    """Store every float32 initializer of `proto` as float16 behind a Cast back to float32."""
    import onnx
    from onnx import numpy_helper

    graph, casts = proto.graph, []
    for i, init in enumerate(graph.initializer):
        if init.data_type != onnx.TensorProto.FLOAT:
            continue
        half = numpy_helper.from_array(numpy_helper.to_array(init).astype(np.float16), f"{init.name}__fp16")
        casts.append(onnx.helper.make_node("Cast", [half.name], [init.name], to=onnx.TensorProto.FLOAT,
                                           name=f"{init.name}__to_fp32"))
        graph.initializer[i].CopyFrom(half)
    for node in reversed(casts):
        graph.node.insert(0, node)


def _wrapper(model):
    import torch

    class DeployWrapper(torch.nn.Module):
        """forward(image) -> (points, depth, mask probability)."""

        def __init__(self, inner):
            super().__init__()
            self.inner = inner

        def forward(self, image):
            points, logits = self.inner(image)
            return points, points[..., 2], torch.sigmoid(logits)

    return DeployWrapper(model).eval()


def trace_onnx(model, image, path: str | os.PathLike, opset: int) -> None:
    """torch's ONNX export of `model` (deploy-wrapped) traced on `image` (a tensor): the one
    set of exporter options, which `optigeo.onnx_import` relies on to rebuild a file's graph."""
    import torch

    with torch.inference_mode(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tracer warnings about shape-dependent Python branches
        torch.onnx.export(_wrapper(model), (image,), str(path), dynamo=False, input_names=[INPUT_NAME],
                          output_names=list(OUTPUT_NAMES), opset_version=opset, do_constant_folding=True)


def depth_within(report: dict, rtol: float) -> bool:
    """Whether `compare_with_torch`'s depth difference is within `rtol` of the depth range."""
    return report["depth_max_abs"] <= rtol * max(report["depth_range"], 1e-12)


def compare_with_torch(model, onnx_path: str | os.PathLike, image: np.ndarray, threads: int = 1) -> dict:
    """Run torch and onnxruntime on `image` (1, 3, H, W) float32; max |diff| per output.

    Returns {"depth_max_abs", "depth_range", "points_max_abs", "mask_max_abs"}.
    """
    import onnxruntime as ort
    import torch

    with torch.inference_mode():
        ref = [t.float().numpy() for t in _wrapper(model)(torch.from_numpy(image))]
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    sess = ort.InferenceSession(str(onnx_path), opts, providers=["CPUExecutionProvider"])
    got = sess.run(list(OUTPUT_NAMES), {INPUT_NAME: image})
    return {
        "points_max_abs": float(np.abs(got[0] - ref[0]).max()),
        "depth_max_abs": float(np.abs(got[1] - ref[1]).max()),
        "depth_range": float(np.ptp(ref[1])),
        "mask_max_abs": float(np.abs(got[2] - ref[2]).max()),
    }


def export_onnx(model, out: str | os.PathLike, cfg: ExportConfig = ExportConfig(), seed: int = 0) -> dict:
    """Export `model` (forward(image) -> points, mask_logits; has `.config`) to `out`.

    The file appears only after onnxruntime reproduces torch on a seeded random
    input within cfg.rtol of the depth range.

    Returns the verification numbers plus input size and metadata.
    Raises:
        ExportVerificationError: the ONNX output differs from torch.
    """
    import onnx
    import torch

    config = model.config
    height, width = size_for_tokens(cfg.tokens, cfg.aspect, config.patch_size)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    model = model.float().eval()
    image = np.random.default_rng(seed).random((1, 3, height, width), dtype=np.float32)
    meta = {"optigeo_format": FORMAT_VERSION, "model_name": config.name, "output_type": config.output,
            "input_height": str(height), "input_width": str(width), "patch_size": str(config.patch_size),
            "weights": cfg.weights}
    with atomic_path(out, suffix=".onnx") as tmp_path:
        tmp = str(tmp_path)
        trace_onnx(model, torch.from_numpy(image), tmp, cfg.opset)
        proto = onnx.load(tmp)
        if cfg.weights == "fp16":
            fp16_weights(proto)
        del proto.metadata_props[:]
        for k, v in meta.items():
            proto.metadata_props.add(key=k, value=v)
        onnx.checker.check_model(proto)
        onnx.save(proto, tmp)
        report = compare_with_torch(model, tmp, image)
        if not depth_within(report, cfg.rtol):
            raise ExportVerificationError(
                f"{out}: onnxruntime depth differs from torch by {report['depth_max_abs']:.3g} "
                f"> {cfg.rtol} x range {report['depth_range']:.3g}; not written")
    return {**report, "path": str(out), "height": height, "width": width, "metadata": meta}
