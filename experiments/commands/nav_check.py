"""`optigeo nav-check --model M --data DIR`: would this depth mark the costmap right?

An open-loop check that takes a minute, before a closed-loop study that takes an
hour. Every frame of a gen-data set (`frames` layout, each frame with its camera pose
`T_world_cam`) is predicted, back-projected to world points and judged by the
costmap's own marking rule (`planners.observation.in_height_band` and
`in_marking_range`, the obstacle layer's: a point marks when min_obstacle_height <= z <=
max_obstacle_height and its 3D range is in [obstacle_min_range, obstacle_max_range)):

- phantom: of the ground-truth floor pixels (world z < FLOOR_Z) in marking range, the
  share whose predicted point marks. A monocular model that puts the near floor 17%
  too close lifts it over the 0.05 m band floor (camera at 0.30 m) and the planner
  sees obstacles everywhere; a few percent already fill the inflated costmap.
- recall: of the ground-truth obstacle pixels (in the band, in range), the share whose
  predicted point marks within HIT_TOL (horizontal) of the true point.
- glass recall: the same on the transparent pixels; `by range` splits it by the true
  point's 3D range (GLASS_RANGES, the last band up to obstacle_max_range), since a pane
  seen from 2 m and lost at 1 m is cleared from the costmap before the robot reaches it.

Rates pool pixels over frames; `worlds` gives them per world. M is any `optigeo
eval` model spec (sensor, M.onnx, student[:M.onnx], custom:...), or `label`: the
dataset's own label (depth.npy) against its clean truth (depth_truth.npy), to judge
training labels (a sensor-labelled or rehabilitated set) by the same rule.
"""

from __future__ import annotations

import argparse

import numpy as np

COMMAND = "nav-check"
HELP = "open-loop check of a depth source by the costmap's marking rule: phantom floor marks, obstacle recall"
FLOOR_Z = 0.02  # m: a ground-truth point this low is floor
HIT_TOL = 0.20  # m: horizontal distance of a marked point to its true point that still counts as a hit
RATES = ("phantom", "recall", "glass_recall")
GLASS_RANGES = (0.0, 1.0, 1.5, 2.0)  # m: lower edges of the glass-recall range bands
LABEL = "label"  # --model label: the dataset's own label is the prediction


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", required=True,
                        help="sensor | label | M.onnx | student[:M.onnx] | custom:M.onnx | C.pt")
    parser.add_argument("--data", required=True, help="gen-data dataset folder (frames with T_world_cam)")
    parser.add_argument("--threads", type=int, default=1, help="inference threads (default 1)")
    parser.add_argument("--limit", type=int, default=None, help="check only the first N frames")
    parser.add_argument("--json", default=None, metavar="PATH", help="also write results as JSON")
    parser.add_argument("--force", action="store_true", help="overwrite an earlier --json of this command")


def _world_points(depth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
    from optigeo.geometry import depth_to_points

    cam = depth_to_points(np.where(np.isfinite(depth) & (depth > 0), depth, 0.0), K)
    with np.errstate(invalid="ignore"):  # no-surface pixels are inf in camera frame, NaN after: never mark
        return cam @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]


def frame_counts(pred: np.ndarray, truth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray,
                 transparent: np.ndarray | None, cfg) -> dict[str, int]:
    """Pixel counts of one frame: floor/obstacle/glass pixels in marking range and how many
    of each the prediction marks (phantoms on the floor, hits on obstacles)."""
    if pred.shape != truth.shape:
        raise ValueError(f"prediction shape {pred.shape} != ground truth {truth.shape}")
    from planners.observation import in_height_band, in_marking_range

    origin = T_world_cam[:3, 3]
    t = _world_points(truth, K, T_world_cam)
    p = _world_points(pred, K, T_world_cam)
    known = np.isfinite(truth) & (truth > 0)
    returned = np.isfinite(pred) & (pred > 0)
    with np.errstate(invalid="ignore"):  # NaN points (no surface) are in no band and no range
        marks = returned & in_height_band(p, cfg) & in_marking_range(p, origin, cfg)
        floor = known & (t[..., 2] < FLOOR_Z) & in_marking_range(t, origin, cfg)
        obstacle = known & in_height_band(t, cfg) & in_marking_range(t, origin, cfg)
        hit = marks & (np.linalg.norm((p - t)[..., :2], axis=-1) <= HIT_TOL)
    glass = obstacle & (np.zeros_like(obstacle) if transparent is None else transparent)
    counts = {"floor_px": int(floor.sum()), "phantom_px": int((floor & marks).sum()),
              "obstacle_px": int(obstacle.sum()), "hit_px": int((obstacle & hit).sum()),
              "glass_px": int(glass.sum()), "glass_hit_px": int((glass & hit).sum())}
    r = np.linalg.norm(t - origin, axis=-1)
    for name, lo, hi in range_bands(cfg):
        band = glass & (r >= lo) & (r < hi)
        counts[f"glass_px_{name}"], counts[f"glass_hit_px_{name}"] = int(band.sum()), int((band & hit).sum())
    return counts


def count_names(cfg) -> list[str]:
    """The keys of `frame_counts`, in order."""
    bands = [f"{kind}_{name}" for name, _, _ in range_bands(cfg) for kind in ("glass_px", "glass_hit_px")]
    return ["floor_px", "phantom_px", "obstacle_px", "hit_px", "glass_px", "glass_hit_px", *bands]


def range_bands(cfg) -> list[tuple[str, float, float]]:
    """(name, lo, hi) of the glass-recall range bands, the last one up to cfg.obstacle_max_range."""
    edges = [e for e in GLASS_RANGES if e < cfg.obstacle_max_range] + [cfg.obstacle_max_range]
    return [(f"{lo:g}-{hi:g}m", lo, hi) for lo, hi in zip(edges[:-1], edges[1:])]


def rates(counts: dict[str, int]) -> dict[str, float | None]:
    """phantom / recall / glass_recall as shares of their pixels (None with no such pixel)."""
    base = {"phantom": ("phantom_px", "floor_px"), "recall": ("hit_px", "obstacle_px"),
            "glass_recall": ("glass_hit_px", "glass_px")}
    for band in (k.removeprefix("glass_px_") for k in counts if k.startswith("glass_px_")):
        base[f"glass_recall_{band}"] = (f"glass_hit_px_{band}", f"glass_px_{band}")
    return {k: (counts[n] / counts[d] if counts[d] else None) for k, (n, d) in base.items()}


def check(model: str, data: str, threads: int = 1, limit: int | None = None) -> dict:
    """Run the check; returns {"config", "summary", "worlds", "frames"} (rates and counts)."""
    from pathlib import Path

    from experiments.commands.eval import make_predictor
    from optigeo import frames
    from optigeo.readers import record_sample
    from planners.config import CostmapConfig

    if limit is not None and limit < 1:
        raise ValueError(f"--limit={limit}: expected at least 1 frame")
    root = Path(data)
    if not (root / "index.txt").is_file():
        raise ValueError(f"--data {data}: not a gen-data dataset (no index.txt); nav-check needs frames "
                         "with their camera pose T_world_cam")
    cfg = CostmapConfig()
    predict = (lambda s: (s.depth, "metric")) if model == LABEL else make_predictor(model, 1000, threads)[0]
    paths = frames.read_index(root)[:limit]
    per_frame, per_world = {}, {}
    total = dict.fromkeys(count_names(cfg), 0)
    for path in paths:
        rec = frames.read_frame(path)
        pose = rec.meta.get("T_world_cam")
        if pose is None:
            raise ValueError(f"{path}: meta.json has no T_world_cam; nav-check needs the camera pose")
        if model == LABEL and rec.depth_truth is None:
            raise ValueError(f"{path}: --model label needs the clean truth beside the label (depth_truth.npy); "
                             "this frame's label is the truth")
        pred, _ = predict(record_sample(rec))
        truth = rec.depth if rec.depth_truth is None else rec.depth_truth  # a sensor label is not the truth
        c = frame_counts(np.asarray(pred, np.float32), truth, rec.K, np.asarray(pose, np.float64),
                         rec.masks.get("transparent"), cfg)
        per_frame[path.name] = c
        world = per_world.setdefault(rec.meta.get("world", "?"), dict.fromkeys(total, 0))
        for k, v in c.items():
            world[k] += v
            total[k] += v
    config = {"model": model, "data": str(data), "frames": len(paths), "floor_z": FLOOR_Z, "hit_tol": HIT_TOL,
              "min_obstacle_height": cfg.min_obstacle_height, "max_obstacle_height": cfg.max_obstacle_height,
              "obstacle_max_range": cfg.obstacle_max_range}
    return {"config": config, "summary": {**rates(total), **total},
            "worlds": {w: {**rates(c), **c} for w, c in sorted(per_world.items())}, "frames": per_frame}


def format_table(result: dict) -> str:
    def cell(v):
        return f"{v:>13.4f}" if v is not None else f"{'-':>13}"

    rows = [("all", result["summary"]), *result["worlds"].items()]
    lines = [f"{'':<18}" + "".join(f"{r:>13}" for r in RATES)]
    lines += [f"{name:<18}" + "".join(cell(row[r]) for r in RATES) for name, row in rows]
    bands = [k.removeprefix("glass_recall_") for k in result["summary"] if k.startswith("glass_recall_")]
    if bands:
        lines.append(f"{'glass recall by':<18}" + "".join(f"{b:>13}" for b in bands))
        lines += [f"{name:<18}" + "".join(cell(row.get(f"glass_recall_{b}")) for b in bands) for name, row in rows]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from experiments.io import claim_output_file, write_output_json

    js = claim_output_file(args.json, COMMAND, flag="--json", force=args.force) if args.json else None
    result = check(args.model, args.data, args.threads, args.limit)
    c = result["config"]
    print(f"model {c['model']}, data {c['data']} ({c['frames']} frames); marking band "
          f"[{c['min_obstacle_height']}, {c['max_obstacle_height']}] m within {c['obstacle_max_range']} m")
    print(format_table(result))
    print(f"phantom = floor pixels whose point would mark; recall = obstacle pixels marked within "
          f"{HIT_TOL} m of the truth")
    if js is not None:
        write_output_json(js, COMMAND, result)
        print(f"wrote {args.json}")
    return 0
