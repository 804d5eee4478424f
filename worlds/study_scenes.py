"""The three transparent-obstacle scenes of the robot study (paper Table
`tab:robot_success`): a closed glass door, a glass partition, glass tables and
display cases in the way.

Layouts are sized for a Unitree-Go2-like base (0.70 x 0.31 x 0.40 m): every
passage is >= 1.0 m wide, every glass obstacle reaches into the 0.05-0.40 m band,
start and goal stay >= 0.6 m clear of any obstacle, and a route around the glass
exists. Room interiors span [0, L] x [0, W]; the start is on the low-x side.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from worlds.assemble import finish_world, simple_room, start_goal
from worlds.builder import Appearance, Builder
from worlds.elements import glass_door, glass_partition, mirror_panel, wall
from worlds.geometry import camera_from_pose2d, look_at
from worlds.glassware import place_glassware
from worlds.props import METAL_KINDS, cabinet, chair, glass_coffee_table, glass_display_case, metal_object
from worlds.world import Region, World

ROBOT_CAMERA_HEIGHT = 0.30  # m, the Go2's front camera


@dataclass(frozen=True)
class StudyConfig:
    """Per-trial randomisation of the study scenes.

    appearance: glass alpha/tint and light ranges.
    start_jitter: half-size (m) of the square start and goal regions.
    max_decals: stickers on the glass door, 0..max (all above 1.0 m).
    glassware: cups, glasses and bottles on and in the glass tables and cases. Without
        it the same seed gives the same room, furniture, start and goal (the glassware
        is still drawn, into a scratch builder, so the random stream is unchanged).
    """

    appearance: Appearance = field(default_factory=Appearance)
    start_jitter: float = 0.3
    max_decals: int = 3
    glassware: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.start_jitter <= 0.4:
            raise ValueError(f"StudyConfig.start_jitter={self.start_jitter}: expected 0 <= value <= 0.4 m")
        if not 0 <= self.max_decals <= 6:
            raise ValueError(f"StudyConfig.max_decals={self.max_decals}: expected 0..6")


def _wall_dressing(b: Builder, name: str, y_wall: float, inward: float, xs: list[float],
                   mats: dict) -> list[dict]:
    """Furniture, a mirror and metal against the wall y = y_wall, at most 0.5 m deep.

    `inward` is +1 for the south wall (room at larger y), -1 for the north wall.
    """
    placed = []
    for k, x in enumerate(xs):
        kind = ["cabinet", "mirror", "metal", "chair", "none"][int(b.rng.integers(5))]
        if kind == "cabinet":
            hx, hy, h = b.uniform(0.3, 0.6), b.uniform(0.18, 0.25), b.uniform(0.5, 1.8)
            cabinet(b, f"{name}{k}", x, y_wall + inward * (hy + 0.01), 0.0, hx, hy, h,
                    b.textured(f"{name}{k}_wood", "flat"))
        elif kind == "mirror":
            mirror_panel(b, f"{name}{k}", (x, y_wall), (0.0, inward), b.uniform(0.5, 1.0),
                         b.uniform(0.3, 0.5), b.uniform(1.6, 2.0))
        elif kind == "metal":
            metal_object(b, f"{name}{k}", x, y_wall + inward * 0.25, "bin" if b.rng.random() < 0.6 else "pole")
        elif kind == "chair":
            chair(b, f"{name}{k}", x, y_wall + inward * 0.25, float(np.pi / 2 * inward) + np.pi, b.plain(f"{name}{k}_mat"))
        placed.append({"kind": kind, "x": x})
    return placed


def _study_views(start, goal, target_xyz) -> list[np.ndarray]:
    """views[0]: robot camera at the start; then a handheld view of the glass and one from the goal."""
    v0 = camera_from_pose2d(start, ROBOT_CAMERA_HEIGHT)
    v1 = look_at((start.x, start.y, 1.3), target_xyz)
    v2 = look_at((goal[0], goal[1], 1.0), target_xyz)
    return [v0, v1, v2]


def glass_door_scene(seed: int, cfg: StudyConfig = StudyConfig()) -> World:
    """A room split by a wall; a closed, frameless glass door on the direct route,
    an open doorway 2.1-2.5 m to one side."""
    b = Builder(np.random.default_rng(seed), cfg.appearance)
    L, W, H = b.uniform(8.0, 9.0), b.uniform(6.8, 7.6), b.uniform(2.6, 3.0)
    mats = simple_room(b, "room", L, W, H)
    xd, y_door = b.uniform(L / 2 - 0.3, L / 2 + 0.3), b.uniform(W / 2 - 0.3, W / 2 + 0.3)
    door_w, open_w = b.uniform(1.0, 1.2), b.uniform(1.1, 1.3)
    side = 1 if b.rng.random() < 0.5 else -1
    room_left = (W - y_door) if side > 0 else y_door
    y_open = y_door + side * b.uniform(2.1, min(2.5, room_left - open_w / 2 - 0.25))
    wall(b, "divider", (xd, 0.0), (xd, W), H, mats["wall"],
         openings=[(y_door, door_w, 2.1), (y_open, open_w, 2.1)])
    door = glass_door(b, "door0", (xd, 0.0), (xd, W), y_door, door_w, 2.1, open_angle=0.0, framed=False,
                      decals=int(b.rng.integers(0, cfg.max_decals + 1)))
    j = cfg.start_jitter
    y_c = y_door
    start_region = Region(1.5 - j, 1.5 + j, y_c - j, y_c + j)
    goal_region = Region(L - 1.5 - j, L - 1.5 + j, y_c - j, y_c + j)
    start, goal = start_goal(b, start_region, goal_region)
    # dress the wall far from the open doorway
    y_wall, inward = (0.0, 1.0) if side > 0 else (W, -1.0)
    xs = [round(xd * f, 4) for f in (0.3, 0.7)] + [round(xd + (L - xd) * f, 4) for f in (0.3, 0.7)]
    dressing = _wall_dressing(b, "dress", y_wall, inward, xs, mats)
    layout = {"L": L, "W": W, "H": H, "divider_x": xd, "door_y": y_door, "door_width": door_w,
              "open_y": y_open, "open_width": open_w, "open_side": side, "door": door, "dressing": dressing}
    views = _study_views(start, goal, (xd, y_door, 1.0))
    return finish_world(b, "glass_door", seed, views, layout, start, goal, start_region, goal_region)


def glass_partition_scene(seed: int, cfg: StudyConfig = StudyConfig()) -> World:
    """A hall with a frameless glass wall across it and a 1.0-1.3 m gap at one end."""
    b = Builder(np.random.default_rng(seed), cfg.appearance)
    L, W, H = b.uniform(9.0, 11.0), b.uniform(5.0, 6.0), b.uniform(2.6, 3.2)
    mats = simple_room(b, "hall", L, W, H)
    xp, gap = b.uniform(L / 2 - 0.4, L / 2 + 0.4), b.uniform(1.0, 1.3)
    gap_south = bool(b.rng.random() < 0.5)
    y0, y1 = (gap, W) if gap_south else (0.0, W - gap)
    n_panes = max(2, int(round((y1 - y0) / 1.2)))
    ph = b.uniform(2.0, H)
    part = glass_partition(b, "partition0", (xp, y0), (xp, y1), ph, n_panes, fittings=bool(b.rng.random() < 0.7))
    j = cfg.start_jitter
    y_c = b.uniform(y0 + 1.2 + j, y1 - 1.2 - j)
    start_region = Region(xp - 2.6 - j, xp - 2.6 + j, y_c - j, y_c + j)
    goal_region = Region(xp + 2.6 - j, xp + 2.6 + j, y_c - j, y_c + j)
    start, goal = start_goal(b, start_region, goal_region)
    # dressing on the wall the partition is anchored to, away from the partition
    y_wall, inward = (W, -1.0) if gap_south else (0.0, 1.0)
    xs = [round(f, 4) for f in (xp - 4.2, xp - 1.5, xp + 1.5, xp + 4.2) if 0.6 < f < L - 0.6]
    dressing = _wall_dressing(b, "dress", y_wall, inward, xs, mats)
    layout = {"L": L, "W": W, "H": H, "partition_x": xp, "gap": gap, "gap_south": gap_south,
              "glass_y": [y0, y1], "partition": part, "dressing": dressing}
    views = _study_views(start, goal, (xp, y_c, 1.0))
    return finish_world(b, "glass_partition", seed, views, layout, start, goal, start_region, goal_region)


def _obstacle_size(b: Builder, kind: str) -> tuple[float, float, float]:
    """(hx, hy, height) in metres of a display case or coffee table."""
    if kind == "case":
        return b.uniform(0.35, 0.5), b.uniform(0.3, 0.45), b.uniform(0.8, 1.1)
    return b.uniform(0.45, 0.6), b.uniform(0.3, 0.45), b.uniform(0.38, 0.45)


def _glass_obstacle(b: Builder, name: str, x: float, y: float, kind: str,
                    size: tuple[float, float, float], glassware: bool = True) -> dict:
    """A glass display case or waterfall coffee table with glassware on (and in) it,
    or bare (the glassware then goes into a scratch builder that is thrown away)."""
    hx, hy, h = size
    dishes = b if glassware else Builder(b.rng, b.appearance)
    shelf = []
    if kind == "case":
        top = glass_display_case(b, name, x, y, 0.0, hx, hy, h)
        shelf = place_glassware(dishes, f"{name}_in", (x, y), (hx - 0.03, hy - 0.03), h / 2 + 0.004,
                                {"cup": int(b.rng.integers(1, 3)), "wine_glass": int(b.rng.integers(0, 2))})
    else:
        top = glass_coffee_table(b, name, x, y, 0.0, hx, hy, h)
    items = place_glassware(dishes, f"{name}_on", (x, y), (hx, hy), top,
                            {"cup": int(b.rng.integers(1, 3)), "wine_glass": int(b.rng.integers(1, 3)),
                             "bottle": int(b.rng.integers(0, 2))})
    return {"kind": kind, "x": x, "y": y, "hx": hx, "hy": hy, "height": h,
            "glassware": items + shelf if glassware else []}


def glass_obstacles_scene(seed: int, cfg: StudyConfig = StudyConfig()) -> World:
    """A room with 2-3 glass display cases / glass coffee tables (with glassware)
    across the straight route; corridors >= 1.5 m stay open along both walls."""
    b = Builder(np.random.default_rng(seed), cfg.appearance)
    L, W, H = b.uniform(10.0, 11.0), b.uniform(6.5, 7.5), b.uniform(2.6, 3.0)
    mats = simple_room(b, "room", L, W, H)
    j = cfg.start_jitter
    y_c = b.uniform(W / 2 - 0.2, W / 2 + 0.2)
    start_region = Region(1.3 - j, 1.3 + j, y_c - j, y_c + j)
    goal_region = Region(L - 1.3 - j, L - 1.3 + j, y_c - j, y_c + j)
    start, goal = start_goal(b, start_region, goal_region)
    kinds = ("case", "table")
    # the first obstacle blocks the straight line midway; the others are staggered
    # beside it, >= 0.3 m apart along x, so at most L/2 +- 2.7 m
    kind0 = kinds[int(b.rng.integers(2))]
    size0 = _obstacle_size(b, kind0)
    x0 = b.uniform(L / 2 - 0.3, L / 2 + 0.3)
    obstacles = [_glass_obstacle(b, "glass0", x0, (start.y + goal[1]) / 2 + b.uniform(-0.1, 0.1), kind0, size0,
                                 cfg.glassware)]
    for k in range(1, int(b.rng.integers(2, 4))):
        kind = kinds[int(b.rng.integers(2))]
        size = _obstacle_size(b, kind)
        x = x0 + (1 if k == 1 else -1) * (size0[0] + size[0] + b.uniform(0.3, 0.6))
        y = y_c + (1 if b.rng.random() < 0.5 else -1) * b.uniform(0.3, 0.8)
        obstacles.append(_glass_obstacle(b, f"glass{k}", round(x, 4), y, kind, size, cfg.glassware))
    xs = [round(f, 4) for f in (L * 0.3, L * 0.5, L * 0.7)]
    dressing = (_wall_dressing(b, "south", 0.0, 1.0, xs, mats)
                + _wall_dressing(b, "north", W, -1.0, xs[::2], mats))
    layout = {"L": L, "W": W, "H": H, "y_c": y_c, "obstacles": obstacles, "dressing": dressing}
    o = obstacles[0]
    views = _study_views(start, goal, (o["x"], o["y"], o["height"] * 0.7))
    return finish_world(b, "glass_obstacles", seed, views, layout, start, goal, start_region, goal_region)


def glass_obstacles_bare_scene(seed: int) -> World:
    """`glass_obstacles` with the same seed, without the glassware."""
    return dataclasses.replace(glass_obstacles_scene(seed, StudyConfig(glassware=False)), name="glass_obstacles_bare")


__all__ = ["StudyConfig", "glass_door_scene", "glass_partition_scene", "glass_obstacles_scene",
           "glass_obstacles_bare_scene", "METAL_KINDS"]
