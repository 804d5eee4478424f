"""`optigeo eval --model M --data DIR`: depth metrics per region (all / transparent / opaque).

M is an exported `.onnx` (torch-free runtime), a `.pt` checkpoint (torch), or
`sensor`: the dataset's raw sensor depth is the prediction (the real-sensor baseline).

Protocol:
- Ground truth: pixels with finite depth > 0 (`Sample.valid`). Regions: `all`;
  `transparent` = valid & transparent mask; `opaque` = valid & not transparent.
- A prediction pixel is a *return* when finite and > 0. Pixels without a return
  (sensor dropout) are not filled: `coverage` is the fraction of the region's
  ground-truth pixels with a return, and the depth metrics are computed on the
  returns only. Read the two together: a sensor with 50% coverage and a small
  AbsRel is still blind on half the region.
- Alignment (`--align`): fitted once per frame on all valid returns, then applied
  before every region's metrics. `auto` = none for metric predictions (sensor,
  metric models), scale_shift for affine models.
- Boundary F1: Depth Pro's scale-invariant boundary F1 (`optigeo.metrics.boundary_f1`)
  on the whole frame, reported in the `all` row. Pairs touching unknown ground
  truth are skipped; a pixel without a return has no predicted edge, so sensor
  holes along object outlines count as missed boundaries (lower recall). When the
  ground truth itself has no boundary (its self-F1 is not 1, e.g. ClearGrasp's
  smoothed real D435 ground truth) BF1 is undefined and left out.
- Radius-1 boundary F1 (`boundary_f1_r1`, MoGe's, the supplement's boundary
  ablation; `optigeo.metrics.boundary_f1_radius`): per region, over pixel pairs
  inside the region with a return at both ends; left out where the region's
  ground truth has no edge.
- Numbers are means over frames of per-frame metrics (frames where a region is
  empty are skipped for that region; `frames` says how many counted). A frame
  whose prediction cannot be aligned (e.g. constant) is listed as not scored.
"""

from __future__ import annotations

import argparse

import numpy as np

COMMAND = "eval"
HELP = "evaluate a model (.onnx | .pt | sensor) on a dataset folder: depth metrics per region"
REGIONS = ("all", "transparent", "opaque")
ALIGNS = ("auto", "scale_shift", "scale", "none")
COLUMNS = (("coverage", "cover"), ("abs_rel", "AbsRel"), ("delta_1.05", "d1.05"), ("delta_1.10", "d1.10"),
           ("delta_1.25", "d1.25"), ("rmse", "RMSE"), ("boundary_f1", "BF1"))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", required=True,
                        help="model.onnx | checkpoint.pt | sensor | student[:M.onnx] | custom:M.onnx | "
                             "custom:module:callable (the study's source specs)")
    parser.add_argument("--data", required=True, help="dataset folder (frames, cleargrasp, transcg or moge layout)")
    parser.add_argument("--align", default="auto", choices=ALIGNS, help="prediction alignment (default auto)")
    parser.add_argument("--regions", default="all,transparent,opaque", help=f"comma list of {REGIONS}")
    parser.add_argument("--tokens", type=int, default=1000, help="token budget for .pt models (default 1000)")
    parser.add_argument("--threads", type=int, default=1, help="inference threads (default 1)")
    parser.add_argument("--limit", type=int, default=None, help="evaluate only the first N frames")
    parser.add_argument("--json", default=None, metavar="PATH", help="also write results as JSON")
    parser.add_argument("--force", action="store_true", help="overwrite an earlier --json of this command")


def _checkpoint_predictor(path: str, tokens: int, threads: int):
    import torch

    from experiments.commands.args import load_checkpoint
    from optigeo.runtime import solve_shift

    torch.set_num_threads(threads)
    net = load_checkpoint(path, "--model")

    def predict(s):
        out = net.infer(s.rgb, num_tokens=tokens)
        shift = solve_shift(out["points"], s.K, out["mask"] if out["mask"].any() else np.ones_like(out["mask"]))
        return out["depth"] + shift
    return predict, net.config.output


def make_predictor(spec: str, tokens: int, threads: int):
    """Return (predict(sample) -> (depth HxW float32 (0/inf/NaN = no return), output kind), output kind or
    None when only the first frame tells). `spec` is parsed by planners.depth_sources.parse_model_spec,
    the study's parser: sensor, student[:M.onnx], custom:M.onnx, custom:module:callable, M.onnx, C.pt."""
    from planners.depth_sources import callable_predictor, parse_model_spec

    try:
        m = parse_model_spec(spec)
    except ValueError as exc:
        raise ValueError(f"--model {spec!r}: {exc}") from None
    if m.kind == "sensor":
        def predict(s):
            if s.sensor_depth is None:
                raise ValueError(f"--model sensor: sample {s.name} has no sensor depth in this dataset")
            return s.sensor_depth, "metric"
        return predict, "metric"
    if m.kind == "oracle":
        raise ValueError("--model oracle: the ground truth would be scored against itself; "
                         "give a model or 'sensor'")
    if m.kind == "onnx":
        from optigeo.runtime import OnnxDepthModel

        model = OnnxDepthModel(m.target, threads=threads)
        kind = model.output_type
        return (lambda s: (model.infer(s.rgb, s.K, points=False).depth, kind)), kind
    if m.kind == "checkpoint":
        fn, kind = _checkpoint_predictor(m.target, tokens, threads)
        return (lambda s: (fn(s), kind)), kind
    fn = callable_predictor(m.target)
    return (lambda s: fn(s.rgb, s.K)), None


def _aligned(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray, align: str) -> np.ndarray:
    from optigeo import alignment

    if align == "none":
        return pred
    if align == "scale":
        return pred * alignment.scale_only(pred, gt, valid)
    a, b = alignment.scale_shift(pred, gt, valid)
    return a * pred + b


def frame_metrics(pred: np.ndarray, s, align: str, regions: list[str]) -> dict:
    """Per-region metrics of one frame (see the module docstring for the protocol)."""
    from optigeo import metrics

    pred = np.asarray(pred, dtype=np.float32)
    if pred.shape != s.depth.shape:
        raise ValueError(f"{s.name}: prediction shape {pred.shape} != ground truth {s.depth.shape}")
    gt_ok = s.valid
    ret = np.isfinite(pred) & (pred > 0)
    both = gt_ok & ret
    if both.sum() < 2:
        return {"error": "fewer than 2 pixels with both ground truth and a prediction"}
    try:
        pred = _aligned(np.where(ret, pred, np.nan), s.depth, both, align)
    except ValueError as exc:  # degenerate prediction (e.g. constant): the frame scores nothing
        return {"error": f"alignment failed: {exc}"}
    trans = s.masks.get("transparent")
    masks = {"all": gt_ok, "transparent": None if trans is None else gt_ok & trans,
             "opaque": None if trans is None else gt_ok & ~trans}
    out = {}
    for r in regions:
        m = masks[r]
        if m is None or not m.any():
            continue
        row = {"coverage": float(ret[m].mean()), "pixels": int(m.sum())}
        if (m & ret).sum() >= 1:
            row.update(metrics.depth_metrics(pred, s.depth, m & ret, align="none"))
        if r == "all":
            if metrics.boundary_f1(s.depth, s.depth) > 0.999:  # gt has edges: F1 defined
                row["boundary_f1"] = float(metrics.boundary_f1(pred, s.depth))
        if metrics.boundary_f1_radius(s.depth, s.depth, m) > 0.999:  # the region has edges: F1 defined
            row["boundary_f1_r1"] = metrics.boundary_f1_radius(pred, s.depth, m)
        out[r] = row
    return out


def summarise(per_frame: dict[str, dict]) -> dict:
    """Mean over frames of every metric, per region, plus the frame count."""
    summary = {}
    for r in REGIONS:
        rows = [f[r] for f in per_frame.values() if r in f]
        if rows:
            keys = sorted({k for row in rows for k in row})
            summary[r] = {k: float(np.mean([row[k] for row in rows if k in row])) for k in keys}
            summary[r]["frames"] = len(rows)
    return summary


def format_table(summary: dict) -> str:
    head = f"{'region':<12}{'frames':>7}" + "".join(f"{h:>9}" for _, h in COLUMNS)
    lines = [head, "-" * len(head)]
    for r, row in summary.items():
        cells = "".join(f"{row[k]:>9.4f}" if k in row else f"{'-':>9}" for k, _ in COLUMNS)
        lines.append(f"{r:<12}{row['frames']:>7}{cells}")
    return "\n".join(lines)


def evaluate(model: str, data: str, align: str = "auto", regions=REGIONS, tokens: int = 1000,
             threads: int = 1, limit: int | None = None) -> dict:
    """Run the protocol; returns {"config", "summary", "frames"}."""
    from optigeo.readers import SampleDataset

    bad = [r for r in regions if r not in REGIONS]
    if bad or not regions:
        raise ValueError(f"--regions: unknown {bad or regions}; valid: {list(REGIONS)}")
    if limit is not None and limit < 1:
        raise ValueError(f"--limit={limit}: expected at least 1 frame")
    if align not in ALIGNS:
        raise ValueError(f"--align {align!r}: expected one of {list(ALIGNS)}")
    ds = SampleDataset(data)
    predict, output_type = make_predictor(model, tokens, threads)
    per_frame = {}
    used_align = align
    for i in range(len(ds) if limit is None else min(limit, len(ds))):
        s = _sample(ds, i, data)
        pred, kind = predict(s)
        output_type = output_type or kind
        used_align = ("none" if output_type == "metric" else "scale_shift") if align == "auto" else align
        per_frame[s.name] = frame_metrics(pred, s, used_align, list(regions))
    config = {"model": model, "data": str(data), "layout": ds.layout, "align": used_align,
              "output_type": output_type, "tokens": tokens, "regions": list(regions)}
    return {"config": config, "summary": summarise(per_frame), "frames": per_frame}


def _sample(ds, i: int, data):
    """ds[i]; a damaged frame file (corrupt .npy / .npz / image, for which numpy and
    zipfile raise their own exception types) becomes a ValueError naming the frame."""
    import pickle
    import zipfile

    try:
        return ds[i]
    except (ValueError, EOFError, zipfile.BadZipFile, pickle.UnpicklingError) as exc:
        raise ValueError(f"{data}: frame {ds.names[i]!r} cannot be read: {exc}") from None


def run(args: argparse.Namespace) -> int:
    from experiments.io import claim_output_file

    js = claim_output_file(args.json, COMMAND, flag="--json", force=args.force) if args.json else None
    regions = [r.strip() for r in args.regions.split(",") if r.strip()]
    result = evaluate(args.model, args.data, args.align, regions, args.tokens, args.threads, args.limit)
    c = result["config"]
    print(f"model {c['model']} ({c['output_type']}), data {c['data']} [{c['layout']}], align {c['align']}")
    print(format_table(result["summary"]))
    print("cover = fraction of ground-truth pixels with a prediction/return; metrics on those pixels.")
    failed = {name: f["error"] for name, f in result["frames"].items() if "error" in f}
    for name, why in failed.items():
        print(f"frame {name} not scored: {why}")
    if js is not None:
        from experiments.io import write_output_json

        write_output_json(js, COMMAND, result)
        print(f"wrote {args.json}")
    return 0
