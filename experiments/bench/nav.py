"""optigeo bench nav: timing of the costmap update and the global planner.

Synthetic D435-like frame at 424x240 (a wall 2 m ahead plus the floor), a 12 x 12 m
static map at 5 cm with a few walls; prints the median milliseconds.
"""

from __future__ import annotations

import math
import time

import numpy as np

from planners.config import CostmapConfig, NavConfig
from planners.costmap import LayeredCostmap
from planners.global_planner import plan
from planners.types import GridMap


def synthetic_frame(w: int = 424, h: int = 240, cam_h: float = 0.35, wall: float = 2.0):
    """(depth (h, w) float32, K, T_world_cam) of a level camera at (0, 0, cam_h) facing +x."""
    fx = w / 2 / math.tan(math.radians(43.5))
    fy = h / 2 / math.tan(math.radians(29.0))
    K = np.array([[fx, 0, w / 2], [0, fy, h / 2], [0, 0, 1.0]])
    yn = (np.arange(h) + 0.5 - h / 2) / fy
    z_floor = np.where(yn > 0, cam_h / np.maximum(yn, 1e-9), np.inf)
    depth = np.minimum(np.full((h, w), wall), z_floor[:, None])
    depth[: h // 6] = 0.0  # a band of missing returns
    T = np.eye(4)
    T[:3, :3] = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)
    T[:3, 3] = (0.0, 0.0, cam_h)
    return depth.astype(np.float32), K, T


HELP = "median ms of the obstacle-layer update, costmap combine + inflation and the global planner"


def add_arguments(parser) -> None:
    parser.add_argument("--repeats", type=int, default=50, help="timed repetitions (median is reported)")
    parser.add_argument("--stride", type=int, default=NavConfig().costmap.pixel_stride, help="depth pixel stride")


def run(args) -> int:
    if args.repeats < 1:
        raise ValueError(f"--repeats {args.repeats}: must be >= 1")
    cfg = NavConfig(costmap=CostmapConfig(pixel_stride=args.stride))
    occ = np.zeros((240, 240), bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[80, :180] = occ[160, 60:] = True
    cm = LayeredCostmap(cfg, GridMap(occ, (-6.0, -6.0), 0.05))
    depth, K, T = synthetic_frame()
    up, comb, pl = [], [], []
    for i in range(args.repeats):
        t0 = time.perf_counter()
        cm.update((0.01 * i, 0.0), depth, K, T)
        t1 = time.perf_counter()
        grid = cm.grid
        t2 = time.perf_counter()
        res = plan(grid, (-5.0, -5.0), (5.0, 5.0), cfg.planner.cost_travel_multiplier)
        t3 = time.perf_counter()
        up.append(t1 - t0), comb.append(t2 - t1), pl.append(t3 - t2)
    ms = lambda v: 1e3 * float(np.median(v))  # noqa: E731
    print(f"obstacle layer update (424x240, stride {args.stride}): {ms(up):.2f} ms")
    print(f"combine + inflate (240x240):                {ms(comb):.2f} ms")
    print(f"plan 12x12 m at 5 cm (corner to corner):    {ms(pl):.2f} ms, path {len(res.path)} cells")
    return 0
