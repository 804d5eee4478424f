"""`optigeo export CKPT --out model.onnx`: checkpoint -> verified ONNX for the torch-free runtime."""

from __future__ import annotations

import argparse
import json

HELP = "export a checkpoint to ONNX (fixed input size, verified against torch with onnxruntime)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", help="optigeo checkpoint (.pt) written by optigeo.checkpoint.save")
    parser.add_argument("--out", required=True, help="output .onnx path (written atomically)")
    parser.add_argument("--tokens", type=int, default=1000, help="patch budget of the input size (default 1000)")
    parser.add_argument("--aspect", type=float, default=1.767, help="input width/height (default 1.767, D435)")
    parser.add_argument("--opset", type=int, default=17, help="ONNX opset (default 17)")
    parser.add_argument("--expect", default=None, metavar="MODEL",
                        help="fail unless the checkpoint holds this model preset (e.g. optigeo-s)")


def run(args: argparse.Namespace) -> int:
    import torch

    from optigeo.checkpoint import load_model
    from optigeo.export import ExportConfig, export_onnx

    torch.set_num_threads(1)  # OpenMP spinning stalls on a shared CPU; export is not timing-critical
    cfg = ExportConfig(tokens=args.tokens, aspect=args.aspect, opset=args.opset)
    model = load_model(args.checkpoint, expect=args.expect)
    report = export_onnx(model, args.out, cfg)
    print(json.dumps(report, indent=2))
    return 0
