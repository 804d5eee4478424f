"""Random indoor worlds for training-data diversity: a floor of 2-3 rooms split by
walls whose doorways hold glass doors (closed or ajar, framed or frameless) or
stay open, a glass partition, wall mirrors, specular metal and furniture clutter
(some with glassware). Views (>= 4) look at glass or mirrors from robot or
handheld heights (0.3-1.6 m) with a clear line of sight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from worlds.assemble import finish_world, simple_room
from worlds.builder import Appearance, Builder
from worlds.elements import glass_door, glass_partition, mirror_panel, wall
from worlds.geometry import look_at, rot2
from worlds.glassware import place_glassware
from worlds.props import (METAL_KINDS, cabinet, chair, glass_coffee_table, glass_display_case,
                          metal_object, table)
from worlds.world import World


@dataclass(frozen=True)
class IndoorConfig:
    """Indoor generator ranges.

    n_rooms: rooms along x (inclusive range).
    clutter_per_room: furniture items per room (inclusive range).
    n_views: camera views aimed at glass or mirrors.
    view_height: camera height range (m).
    """

    appearance: Appearance = field(default_factory=Appearance)
    n_rooms: tuple[int, int] = (2, 3)
    clutter_per_room: tuple[int, int] = (1, 3)
    n_views: int = 6
    view_height: tuple[float, float] = (0.3, 1.6)

    def __post_init__(self) -> None:
        if not 1 <= self.n_rooms[0] <= self.n_rooms[1] <= 4:
            raise ValueError(f"IndoorConfig.n_rooms={self.n_rooms}: expected 1 <= min <= max <= 4")
        if not 0 <= self.clutter_per_room[0] <= self.clutter_per_room[1] <= 5:
            raise ValueError(f"IndoorConfig.clutter_per_room={self.clutter_per_room}: expected 0..5")
        if not 4 <= self.n_views <= 32:
            raise ValueError(f"IndoorConfig.n_views={self.n_views}: expected 4..32")
        if not 0.1 <= self.view_height[0] <= self.view_height[1] <= 2.0:
            raise ValueError(f"IndoorConfig.view_height={self.view_height}: expected 0.1..2.0 m")


class _Free:
    """Axis-aligned rectangles already taken on the floor (for clutter placement)."""

    def __init__(self) -> None:
        self.rects: list[tuple[float, float, float, float]] = []

    def fits(self, x0, x1, y0, y1, margin=0.35) -> bool:
        return all(x1 + margin <= a or x0 - margin >= c or y1 + margin <= b or y0 - margin >= d
                   for a, c, b, d in self.rects)

    def take(self, x0, x1, y0, y1) -> None:
        self.rects.append((x0, x1, y0, y1))


def _clutter(b: Builder, name: str, room: tuple[float, float, float, float], free: _Free) -> dict | None:
    """One random furniture item inside `room` = (x0, x1, y0, y1), or None if nothing fits."""
    kind = ["table", "glass_table", "coffee", "case", "cabinet", "chair", "metal"][int(b.rng.integers(7))]
    hx, hy = b.uniform(0.3, 0.7), b.uniform(0.25, 0.5)
    if kind in ("chair", "metal"):
        hx = hy = 0.25
    for _ in range(30):
        x, y = b.uniform(room[0] + hx + 0.1, room[1] - hx - 0.1), b.uniform(room[2] + hy + 0.1, room[3] - hy - 0.1)
        if free.fits(x - hx, x + hx, y - hy, y + hy):
            break
    else:
        return None
    free.take(x - hx, x + hx, y - hy, y + hy)
    top = None
    if kind in ("table", "glass_table"):
        top = table(b, name, x, y, 0.0, hx, hy, b.uniform(0.7, 0.78), b.textured(f"{name}_top", "checker", 3.0),
                    b.plain(f"{name}_legs"), glass_top=kind == "glass_table")
    elif kind == "coffee":
        top = glass_coffee_table(b, name, x, y, 0.0, hx, hy, b.uniform(0.38, 0.45))
    elif kind == "case":
        top = glass_display_case(b, name, x, y, 0.0, hx, hy, b.uniform(0.8, 1.1))
    elif kind == "cabinet":
        cabinet(b, name, x, y, 0.0, hx, hy, b.uniform(0.5, 1.9), b.textured(f"{name}_wood", "flat"))
    elif kind == "chair":
        chair(b, name, x, y, b.uniform(-math.pi, math.pi), b.plain(f"{name}_mat"))
    else:
        metal_object(b, name, x, y, METAL_KINDS[int(b.rng.integers(len(METAL_KINDS)))])
    item = {"kind": kind, "x": x, "y": y, "hx": hx, "hy": hy}
    if top is not None and hx > 0.35 and b.rng.random() < 0.7:
        item["glassware"] = place_glassware(b, f"{name}_g", (x, y), (hx - 0.04, hy - 0.04), top,
                                            {"cup": int(b.rng.integers(1, 4)), "wine_glass": int(b.rng.integers(1, 4))})
    return item


def _aim_views(b: Builder, cfg: IndoorConfig, targets: list[dict], bounds, free: _Free):
    """Callable(model) -> views: eyes 1-3 m from a target, inside the floor, with the
    first ray hit from the eye to the target on the target element."""

    def make(model: mujoco.MjModel) -> list[np.ndarray]:
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        views, gid = [], np.zeros(1, np.int32)
        for k in range(400):
            if len(views) >= cfg.n_views:
                break
            t = targets[k % len(targets)] if k < 4 * len(targets) else targets[int(b.rng.integers(len(targets)))]
            n = np.asarray(t["normal"], float) * (1 if t["mirror"] or b.rng.random() < 0.5 else -1)
            d2 = rot2(b.uniform(-0.8, 0.8)) @ n * b.uniform(1.0, 3.0)
            eye = np.array([t["point"][0] + d2[0], t["point"][1] + d2[1], b.uniform(*cfg.view_height)])
            if not (bounds[0] + 0.3 < eye[0] < bounds[1] - 0.3 and bounds[2] + 0.3 < eye[1] < bounds[3] - 0.3):
                continue
            if not free.fits(eye[0], eye[0], eye[1], eye[1], 0.3):  # not inside or against furniture
                continue
            aim = np.array(t["point"], float) + np.array([0.0, 0.0, b.uniform(-0.3, 0.3)])
            vec = aim - eye
            dist = mujoco.mj_ray(model, data, eye, vec / np.linalg.norm(vec), None, 1, -1, gid)
            if dist < 0 or not model.geom(int(gid[0])).name.startswith(t["element"] + "/"):
                continue
            views.append(look_at(eye, aim))
        if len(views) < 4:
            raise ValueError(f"indoor_random: only {len(views)} clear views of glass or mirrors found")
        return views

    return make


def indoor_scene(seed: int, cfg: IndoorConfig = IndoorConfig()) -> World:
    """A random multi-room indoor floor with glass doors, a partition, mirrors and clutter."""
    b = Builder(np.random.default_rng(seed), cfg.appearance)
    n_rooms = int(b.rng.integers(cfg.n_rooms[0], cfg.n_rooms[1] + 1))
    L, W, H = b.uniform(4.0, 5.0) * n_rooms, b.uniform(6.0, 8.0), b.uniform(2.6, 3.0)
    mats = simple_room(b, "floor", L, W, H)
    free, targets, layout = _Free(), [], {"L": L, "W": W, "H": H, "walls": [], "clutter": []}
    xs = [0.0] + [round(L * k / n_rooms + b.uniform(-0.4, 0.4), 4) for k in range(1, n_rooms)] + [L]
    for k, xw in enumerate(xs[1:-1]):
        n_open = 1 if b.rng.random() < 0.6 else 2
        centres = [b.uniform(1.0, W / 2 - 0.8), b.uniform(W / 2 + 0.8, W - 1.0)][:n_open]
        widths = [b.uniform(1.0, 1.3) for _ in centres]
        wall(b, f"wall{k}", (xw, 0.0), (xw, W), H, mats["wall"], openings=[(c, w, 2.1) for c, w in zip(centres, widths)])
        for j, (c, w) in enumerate(zip(centres, widths)):
            free.take(xw - 1.0, xw + 1.0, c - w / 2, c + w / 2)  # keep doorways passable
            if j == 0 or b.rng.random() < 0.5:
                angle = 0.0 if b.rng.random() < 0.5 else b.uniform(0.3, 1.3) * (1 if b.rng.random() < 0.5 else -1)
                name = f"door{k}_{j}"
                door = glass_door(b, name, (xw, 0.0), (xw, W), c, w, 2.1, open_angle=angle,
                                  framed=bool(b.rng.random() < 0.5), decals=int(b.rng.integers(0, 3)))
                targets.append({"element": name, "point": (xw, c, 1.0), "normal": (1.0, 0.0), "mirror": False})
                layout["walls"].append({"x": xw, "door": door, "y": c, "width": w})
            else:
                layout["walls"].append({"x": xw, "door": None, "y": c, "width": w})
    rooms = [(xs[k] + 0.05, xs[k + 1] - 0.05, 0.0, W) for k in range(n_rooms)]
    # a glass partition across part of one room, parallel to x, leaving >= 1.0 m each side
    r = rooms[int(b.rng.integers(n_rooms))]
    yp = b.uniform(2.0, W - 2.0)
    px0, px1 = r[0] + b.uniform(1.0, 1.4), r[1] - b.uniform(0.0, 1.0)
    if px1 - px0 > 1.0 and free.fits(px0, px1, yp - 0.01, yp + 0.01, 1.0):
        layout["partition"] = glass_partition(b, "partition0", (px0, yp), (px1, yp), b.uniform(1.9, H), 2)
        free.take(px0, px1, yp - 0.01, yp + 0.01)
        targets.append({"element": "partition0", "point": ((px0 + px1) / 2, yp, 1.0), "normal": (0.0, 1.0),
                        "mirror": False})
    # one or two wall mirrors on the long walls
    for k in range(int(b.rng.integers(1, 3))):
        y_wall, inward = (0.0, 1.0) if k == 0 else (W, -1.0)
        mx, mw = b.uniform(1.0, L - 1.0), b.uniform(0.6, 1.2)
        if free.fits(mx - mw / 2, mx + mw / 2, y_wall - 0.1, y_wall + 0.1, 0.5) and min(abs(mx - x) for x in xs) > mw:
            mirror_panel(b, f"mirror{k}", (mx, y_wall), (0.0, inward), mw, b.uniform(0.2, 0.5), b.uniform(1.6, 2.0))
            free.take(mx - mw / 2, mx + mw / 2, min(y_wall, y_wall + inward * 0.3), max(y_wall, y_wall + inward * 0.3))
            targets.append({"element": f"mirror{k}", "point": (mx, y_wall, 1.1), "normal": (0.0, inward),
                            "mirror": True})
    for k, room in enumerate(rooms):
        for j in range(int(b.rng.integers(cfg.clutter_per_room[0], cfg.clutter_per_room[1] + 1))):
            item = _clutter(b, f"item{k}_{j}", room, free)
            if item is not None:
                layout["clutter"].append(item)
                if "glassware" in item or item["kind"] in ("coffee", "case", "glass_table"):
                    targets.append({"element": f"item{k}_{j}", "point": (item["x"], item["y"], 0.5),
                                    "normal": (1.0, 0.0), "mirror": False})
    layout["targets"] = [t["element"] for t in targets]
    return finish_world(b, "indoor_random", seed, _aim_views(b, cfg, targets, (0.0, L, 0.0, W), free), layout)
