"""Shared steps of every generator: the room look, compiling a Builder into a
`World`, and sampling start/goal poses inside regions."""

from __future__ import annotations

import math

import numpy as np

from worlds.builder import Builder
from worlds.elements import room_shell
from worlds.static_map import static_map
from worlds.world import Pose2D, Region, World


def room_materials(b: Builder, prefix: str = "room") -> dict[str, str]:
    """Random wall (textured), floor (checker tiles) and ceiling (plain) materials."""
    return {"wall": b.textured(f"{prefix}_wall", "gradient" if b.rng.random() < 0.5 else "flat", 0.5),
            "floor": b.textured(f"{prefix}_floor", "checker", 2.0),
            "ceiling": b.plain(f"{prefix}_ceiling", b.colour(0.75, 0.95))}


def simple_room(b: Builder, name: str, L: float, W: float, H: float,
                openings: dict | None = None) -> dict[str, str]:
    """Room shell over [0, L] x [0, W] with random materials and 1-3 lights; returns the materials."""
    mats = room_materials(b, name)
    room_shell(b, name, 0.0, L, 0.0, W, H, mats["wall"], mats["floor"], mats["ceiling"], openings=openings)
    b.lights(0.5, L - 0.5, 0.5, W - 0.5, H)
    return mats


def sample_in(b: Builder, region: Region) -> tuple[float, float]:
    """Uniform point in a region (rounded like every sampled value)."""
    return b.uniform(region.xmin, region.xmax), b.uniform(region.ymin, region.ymax)


def start_goal(b: Builder, start_region: Region, goal_region: Region,
               yaw_jitter: float = 0.15) -> tuple[Pose2D, tuple[float, float]]:
    """Start pose facing roughly toward a goal sampled in its region."""
    sx, sy = sample_in(b, start_region)
    goal = sample_in(b, goal_region)
    yaw = math.atan2(goal[1] - sy, goal[0] - sx) + b.uniform(-yaw_jitter, yaw_jitter)
    return Pose2D(sx, sy, round(yaw, 4)), goal


def _plain(v):
    """Make numpy scalars/arrays and tuples JSON-serialisable."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, np.generic):
        return v.item()
    return v


def finish_world(b: Builder, name: str, seed: int, views, layout: dict,
                 start: Pose2D | None = None, goal: tuple[float, float] | None = None,
                 start_region: Region | None = None, goal_region: Region | None = None) -> World:
    """Compile the builder and wrap everything into a `World`.

    `views` is a list of T_world_cam or a callable(model) -> list.
    params = {"layout": layout, "materials": ..., "lights": ..., "start", "goal"}.
    """
    spec, model, xml = b.finish()
    if callable(views):  # views that need the compiled model (line-of-sight checks)
        views = views(model)
    params = {"layout": layout, **b.params}
    if start is not None:
        params["start"] = list(start)
        params["goal"] = list(goal)
    return World(name=name, seed=seed, spec=spec, model=model, xml=xml, static_map=static_map(model),
                 views=tuple(np.asarray(v, dtype=np.float64) for v in views), start=start, goal=goal,
                 start_region=start_region, goal_region=goal_region, params=_plain(params))
