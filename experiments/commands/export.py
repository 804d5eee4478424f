"""`optigeo export CKPT --out model.onnx`: checkpoint -> verified ONNX for the torch-free runtime."""

from __future__ import annotations

import argparse
import json

HELP = "export a checkpoint to ONNX (fixed input size, verified against torch with onnxruntime)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", help="optigeo checkpoint (.pt) written by optigeo.checkpoint.save")
    parser.add_argument("--out", required=True, help="output .onnx path (written atomically; an existing file "
                                                     "only with --force, and only an optigeo export)")
    parser.add_argument("--force", action="store_true", help="overwrite an ONNX file optigeo exported earlier")
    parser.add_argument("--tokens", type=int, default=1000, help="patch budget of the input size (default 1000)")
    parser.add_argument("--aspect", type=float, default=1.767, help="input width/height (default 1.767, D435)")
    parser.add_argument("--opset", type=int, default=17, help="ONNX opset (default 17)")
    parser.add_argument("--weights", default="fp32", choices=("fp32", "fp16"),
                        help="weight storage: fp16 halves the file, compute stays fp32 (default fp32)")
    parser.add_argument("--expect", default=None, metavar="MODEL",
                        help="fail unless the checkpoint holds this model preset (e.g. optigeo-s)")


def exported_by_optigeo(path) -> bool:
    """Whether `path` is an ONNX file `optigeo export` wrote (its optigeo_format metadata)."""
    try:
        import onnx

        return any(p.key == "optigeo_format" for p in onnx.load(str(path), load_external_data=False).metadata_props)
    except Exception:  # not ONNX at all
        return False


def run(args: argparse.Namespace) -> int:
    import torch

    from experiments.commands.args import load_checkpoint
    from experiments.io import claim_output_file
    from optigeo.export import ExportConfig, export_onnx

    out = claim_output_file(args.out, "export", flag="--out", force=args.force, owned=exported_by_optigeo)
    if out.suffix != ".onnx":
        raise ValueError(f"--out {args.out!r}: expected a path ending in .onnx")
    torch.set_num_threads(1)  # OpenMP spinning stalls on a shared CPU; export is not timing-critical
    cfg = ExportConfig(tokens=args.tokens, aspect=args.aspect, opset=args.opset, weights=args.weights)
    model = load_checkpoint(args.checkpoint, "checkpoint", expect=args.expect)
    report = export_onnx(model, out, cfg)
    print(json.dumps(report, indent=2))
    return 0
