"""An exported student ONNX back into a trainable PointMapModel (the weights of a shipped file).

`optigeo export` folds every BatchNorm into the convolution before it, so the file holds
W' = W * gamma / sqrt(var + eps) and b' = beta - mean * gamma / sqrt(var + eps) under
exporter names (`onnx::Conv_123`), and the BatchNorm statistics are gone. The import puts
W' in the convolution and b' in a BatchNorm set to the identity (mean 0, var 1 - eps,
gamma 1, beta b'): in eval mode that is the file's function. Training in batch-statistics
mode would replace the identity statistics at once, so a model imported this way is
fine-tuned with `TrainConfig.freeze_norm` (BatchNorm in eval mode, gamma and beta learnt).

Which folded tensor belongs to which layer is read off a probe: the same model, built from
the same config with distinct seeded weights and identity statistics, exported the same
way (`export.trace_onnx`). Both graphs have the same nodes in the same order, so an input
slot of a probe node and the same slot in the file hold the same tensor, and the probe's
values say which parameter it is. The import is accepted only when torch reproduces the
file on a seeded input (as `export_onnx` checks).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import torch
from torch import nn

from optigeo.export import compare_with_torch, depth_within, trace_onnx
from optigeo.models import PointMapModel, build_model

NAME_PREFIX = "inner."  # the export wrapper's attribute holding the model
VERIFY_RTOL = 1e-3  # max |depth diff| / depth range, as export_onnx's fp32 check


def _onnx_tensors(proto) -> dict[str, np.ndarray]:
    """Initializers and Constant-node values by name (fp16 storage read back as float32)."""
    import onnx
    from onnx import numpy_helper

    out = {i.name: numpy_helper.to_array(i) for i in proto.graph.initializer}
    for node in proto.graph.node:
        if node.op_type == "Constant" and node.attribute and node.attribute[0].type == onnx.AttributeProto.TENSOR:
            out[node.output[0]] = numpy_helper.to_array(node.attribute[0].t)
        if node.op_type == "Cast" and node.input[0] in out and node.input[0].endswith("__fp16"):
            out[node.output[0]] = out[node.input[0]].astype(np.float32)
        if node.op_type == "Identity" and node.input[0] in out:  # the exporter's shared equal tensors
            out[node.output[0]] = out[node.input[0]]
    return {k: v for k, v in out.items() if v.dtype in (np.float32, np.float16)}


def _metadata(proto, path: Path) -> dict[str, str]:
    meta = {p.key: p.value for p in proto.metadata_props}
    missing = [k for k in ("optigeo_format", "model_name", "output_type", "input_height", "input_width")
               if k not in meta]
    if missing:
        raise ValueError(f"{path}: not an `optigeo export` file (metadata {missing} missing)")
    return meta


def batch_norms(model: nn.Module) -> list[nn.modules.batchnorm._BatchNorm]:
    """Every BatchNorm layer of `model` (what the export folds, and `freeze_norm` freezes)."""
    return [m for m in model.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]


def _identity_norms(model: nn.Module) -> None:
    with torch.no_grad():
        for bn in batch_norms(model):
            bn.running_mean.zero_()
            bn.running_var.fill_(1.0 - bn.eps)
            bn.weight.fill_(1.0)


def _nodes(proto) -> list[tuple[str, list[str]]]:
    """(op type, input names) of every node, in graph order, but those that only pass a stored
    tensor on (fp16 storage casts, the exporter's Identity for a tensor it shares)."""
    return [(n.op_type, list(n.input)) for n in proto.graph.node
            if not n.name.endswith("__to_fp32") and n.op_type != "Identity"]


def _probe(model: PointMapModel, height: int, width: int, opset: int, seed: int):
    """Export `model` with distinct seeded parameters; its ONNX graph."""
    import onnx

    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():
            p.copy_(torch.rand(p.shape, generator=gen) + 0.5)  # distinct, nonzero, no sign flips
    _identity_norms(model)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "probe.onnx")
        trace_onnx(model, torch.rand((1, 3, height, width), generator=gen), path, opset)
        return onnx.load(path)


def _owners(model: PointMapModel, probe) -> dict[tuple[int, int], tuple[str, bool]]:
    """(node, input slot) of the probe graph -> (the parameter that input carries, whether it
    is stored transposed), found by its name, else by its values. Slots, not names: an
    export shares one tensor between equal parameters (zero biases), so a file's names need
    not be the probe's."""
    params = {k: v.detach().numpy() for k, v in model.named_parameters()}
    by_size: dict[int, list[str]] = {}
    for k, v in params.items():
        by_size.setdefault(v.size, []).append(k)
    tensors = _onnx_tensors(probe)
    found: dict[str, tuple[str, bool] | None] = {}
    for name, value in tensors.items():
        if name.startswith(NAME_PREFIX) and name[len(NAME_PREFIX):] in params:
            found[name] = (name[len(NAME_PREFIX):], False)
            continue
        value = value.astype(np.float32)
        hits = [(k, False) for k in by_size.get(value.size, [])
                if np.allclose(params[k].ravel(), value.ravel(), rtol=1e-5)]
        if not hits and value.ndim == 2:  # a Linear's weight stored transposed for a MatMul
            hits = [(k, True) for k in by_size.get(value.size, [])
                    if params[k].ndim == 2 and np.allclose(params[k].T.ravel(), value.ravel(), rtol=1e-5)]
        found[name] = hits[0] if len(hits) == 1 else None
    return {(i, j): found[x] for i, (_, inputs) in enumerate(_nodes(probe)) for j, x in enumerate(inputs)
            if found.get(x) is not None}


def import_onnx(path: str | os.PathLike, model_name: str, overrides: dict | None = None,
                seed: int = 0) -> PointMapModel:
    """The model `optigeo export` wrote to `path`, as a PointMapModel (eval mode, BatchNorm identity).

    `model_name` / `overrides` build the architecture (the file records its preset name and
    output type; a wrong preset or head size fails the checks). Raises FileNotFoundError for
    a missing file, ValueError for a file that is not an optigeo export of that model or
    that torch does not reproduce.
    """
    import onnx

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"ONNX file not found: {path}")
    try:
        proto = onnx.load(str(path))
    except Exception as exc:  # protobuf raises its own types for foreign files
        raise ValueError(f"{path}: not a readable ONNX file ({type(exc).__name__})") from None
    meta = _metadata(proto, path)
    overrides = dict(overrides or {})
    if meta["model_name"] != model_name:
        raise ValueError(f"{path}: holds model {meta['model_name']!r}, not {model_name!r}")
    overrides.setdefault("output", meta["output_type"])
    if overrides["output"] != meta["output_type"]:
        raise ValueError(f"{path}: output {meta['output_type']!r}, overrides say {overrides['output']!r}")
    height, width = int(meta["input_height"]), int(meta["input_width"])
    opset = max(o.version for o in proto.opset_import if o.domain in ("", "ai.onnx"))

    model = build_model(model_name, **overrides).float().eval()
    probe = _probe(model, height, width, opset, seed)
    owners = _owners(model, probe)
    nodes, weights = _nodes(proto), _onnx_tensors(proto)
    if [op for op, _ in nodes] != [op for op, _ in _nodes(probe)]:
        raise ValueError(f"{path}: its graph is not the export of {model_name} with overrides {overrides} "
                         "(node types differ; another model, head size or torch version?)")
    params = dict(model.named_parameters())
    values = {}
    for (i, j), (param, transposed) in owners.items():
        name = nodes[i][1][j]
        if name not in weights:
            raise ValueError(f"{path}: node {i} input {name!r} is not a stored tensor; another export?")
        value = torch.from_numpy(weights[name].astype(np.float32))
        shape = params[param].shape
        if value.numel() != params[param].numel():
            raise ValueError(f"{path}: tensor {name!r} has {value.numel()} values, {param} needs "
                             f"{params[param].numel()}")
        values[param] = value.reshape(shape[::-1]).T if transposed else value.reshape(shape)
    if not values:
        raise ValueError(f"{path}: none of its tensors is a parameter of {model_name}")
    # a parameter the graph never reads (a ViT's final norm under forward_intermediates) keeps its built value;
    # one it reads but that was not found fails the check below
    _identity_norms(model)
    with torch.no_grad():
        for param, value in values.items():
            params[param].copy_(value)
    image = np.random.default_rng(seed).random((1, 3, height, width), dtype=np.float32)
    report = compare_with_torch(model, path, image)
    if not depth_within(report, VERIFY_RTOL) or not report["mask_max_abs"] <= 1e-3:
        raise ValueError(f"{path}: the imported weights do not reproduce the file (depth differs by "
                         f"{report['depth_max_abs']:.3g}, range {report['depth_range']:.3g}; mask by "
                         f"{report['mask_max_abs']:.3g}); is it {model_name} with overrides {overrides}?")
    return model
