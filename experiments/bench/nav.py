"""optigeo bench nav: the control step of each navigation profile and local controller.

A synthetic D435-like frame at 424x240 (a wall 2 m ahead, the floor, a band of missing
returns) seen from a robot on a 12 x 12 m static map at 5 cm with a few walls. One
row per (profile, controller) with the median milliseconds of the three parts of a
control tick that gets a frame and replans: the costmap update with the frame (every
costmap of the profile updated), the global plan (grid + inflation + Dijkstra) and the
local controller's command; `step` is their sum, the worst tick (the study controls at
10 Hz, a 100 ms budget).
"""

from __future__ import annotations

import math
import time

import numpy as np

from planners.config import LOCAL_CONTROLLERS, NAV_PROFILES, nav_config
from planners.global_planner import plan
from planners.navigator import Navigator
from planners.types import Command, GridMap, Pose2D

HELP = "median ms of a control step (costmap update, plan, controller) per navigation profile and local controller"
GOAL = (5.0, 5.0)


def synthetic_frame(w: int = 424, h: int = 240, cam_h: float = 0.35, wall: float = 2.0,
                    at: tuple[float, float] = (0.0, 0.0)):
    """(depth (h, w) float32, K, T_world_cam) of a level camera at (at, cam_h) facing +x."""
    fx = w / 2 / math.tan(math.radians(43.5))
    fy = h / 2 / math.tan(math.radians(29.0))
    K = np.array([[fx, 0, w / 2], [0, fy, h / 2], [0, 0, 1.0]])
    yn = (np.arange(h) + 0.5 - h / 2) / fy
    z_floor = np.where(yn > 0, cam_h / np.maximum(yn, 1e-9), np.inf)
    depth = np.minimum(np.full((h, w), wall), z_floor[:, None])
    depth[: h // 6] = 0.0  # a band of missing returns
    T = np.eye(4)
    T[:3, :3] = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)
    T[:3, 3] = (at[0], at[1], cam_h)
    return depth.astype(np.float32), K, T


def static_map() -> GridMap:
    """12 x 12 m at 5 cm: the border and two walls that make the path wind."""
    occ = np.zeros((240, 240), bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[80, :180] = occ[160, 60:] = True
    return GridMap(occ, (-6.0, -6.0), 0.05)


def add_arguments(parser) -> None:
    parser.add_argument("--repeats", type=int, default=20, help="timed control steps per row (median is reported)")
    parser.add_argument("--profiles", default=",".join(NAV_PROFILES),
                        help=f"navigation profiles, of {list(NAV_PROFILES)}")
    parser.add_argument("--controllers", default=",".join(LOCAL_CONTROLLERS),
                        help=f"local controllers, of {list(LOCAL_CONTROLLERS)}")
    parser.add_argument("--stride", type=int, default=None, help="depth pixel stride (default: the profile's)")


def _names(text: str, valid, flag: str) -> list[str]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    bad = [n for n in names if n not in valid]
    if not names or bad:
        raise ValueError(f"{flag} {text!r}: expected some of {sorted(valid)}")
    return names


def time_step(profile: str, controller: str, repeats: int, stride: int | None = None) -> dict[str, float]:
    """Median ms of {update, plan, control, step} over `repeats` ticks, robot at (-5, -5) moving +x."""
    overrides = {"local_controller": controller, **({"pixel_stride": stride} if stride else {})}
    cfg = nav_config(profile, overrides)
    nav = Navigator(cfg, static_map(), GOAL)
    parts: dict[str, list[float]] = {"update": [], "plan": [], "control": []}
    speed = Command(0.3, 0.0)
    for i in range(repeats + 1):
        pose = Pose2D(-5.0 + 0.01 * i, -5.0, 0.0)
        depth, K, T = synthetic_frame(at=(pose.x + 0.3, pose.y))
        t0 = time.perf_counter()
        nav.costmap.update(pose, depth, K, T)  # no sim time: every costmap updates
        t1 = time.perf_counter()
        result = plan(nav.costmap.grid, (pose.x, pose.y), GOAL, cfg.planner.cost_travel_multiplier)
        t2 = time.perf_counter()
        nav.controller.compute(pose, result.path, nav.costmap.controller_grid, speed, period=0.1)
        t3 = time.perf_counter()
        if i:  # the first tick builds caches
            for key, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2)):
                parts[key].append(1e3 * dt)
    out = {k: float(np.median(v)) for k, v in parts.items()}
    out["step"] = float(np.median(np.sum([parts[k] for k in parts], axis=0)))
    return out


def run(args) -> int:
    if args.repeats < 1:
        raise ValueError(f"--repeats {args.repeats}: must be >= 1")
    if args.stride is not None and not 1 <= args.stride <= 64:
        raise ValueError(f"--stride {args.stride}: must be in 1..64")
    profiles = _names(args.profiles, NAV_PROFILES, "--profiles")
    controllers = _names(args.controllers, LOCAL_CONTROLLERS, "--controllers")
    print(f"control step, median of {args.repeats} ticks with a 424x240 frame and a replan, ms")
    print(f"{'profile':8s} {'controller':10s} {'update':>8s} {'plan':>8s} {'control':>8s} {'step':>8s}")
    for p in profiles:
        for c in controllers:
            r = time_step(p, c, args.repeats, args.stride)
            print(f"{p:8s} {c:10s} {r['update']:8.2f} {r['plan']:8.2f} {r['control']:8.2f} {r['step']:8.2f}")
    return 0
