"""ClearGrasp-like tabletop glassware scenes (the paper's object-centric optical
subset, suppl. "Targeted Data Generation Details"): an opaque textured table
with 3-6 cups and 3-6 wine glasses (plus optional bottles), centre spacing
>= 0.12 m, in a dressed room, seen from 0.3-1.3 m (the D435's calibrated range)
at several angles, with an extra focus light on the table.

The views copy ClearGrasp's real D435 capture geometry (handheld / arm camera
above the table looking down 30-70 deg at a group of objects 0.35-1.3 m away):
each view aims at a point between one object and the group's centroid, so a
few objects fill a few percent of the image and the background behind a glass
is mostly the table top a few cm to ~20 cm behind it.

`OBJECT_CENTRIC` instead gives the paper's rendering recipe: no bottles, a
larger room and 8 orbit views 1.2-2.0 m out with per-view focal lengths
(worlds.orbit); its views' focal lengths are in params["layout"]["views"].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from worlds.assemble import finish_world, room_materials
from worlds.builder import Appearance, Builder
from worlds.elements import mirror_panel, room_shell
from worlds.geometry import look_at
from worlds.glassware import place_glassware
from worlds.orbit import OrbitConfig, orbit_views
from worlds.props import cabinet, chair, metal_object, table
from worlds.world import World


@dataclass(frozen=True)
class TabletopConfig:
    """Tabletop scene ranges.

    cups, wine_glasses, bottles: inclusive count ranges.
    spacing: minimum centre distance between glassware (m).
    view_distance: camera-to-aim-point distance range (m); the eye also stays
        within 0.3-1.3 m of the glassware centroid.
    view_elevation_deg: camera elevation above the table plane (degrees).
    min_clearance: smallest eye-to-glassware distance (m); keeps glass beyond
        the D435's min-Z (0.28 m).
    n_views: number of orbiting views.
    room_size: range of the room's length and width (m).
    views: "cleargrasp" (the close capture views above) or "orbit" (the
        paper's rendering orbit, drawn by `orbit`; n_views and the view_*
        fields are then unused).
    orbit: orbit view ranges when views == "orbit".
    """

    appearance: Appearance = field(default_factory=Appearance)
    cups: tuple[int, int] = (3, 6)
    wine_glasses: tuple[int, int] = (3, 6)
    bottles: tuple[int, int] = (0, 2)
    spacing: float = 0.12
    view_distance: tuple[float, float] = (0.45, 0.95)
    view_elevation_deg: tuple[float, float] = (30.0, 70.0)
    min_clearance: float = 0.35
    n_views: int = 6
    room_size: tuple[float, float] = (4.0, 5.0)
    views: Literal["cleargrasp", "orbit"] = "cleargrasp"
    orbit: OrbitConfig = field(default_factory=OrbitConfig)

    def __post_init__(self) -> None:
        for name in ("cups", "wine_glasses", "bottles"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi <= 8:
                raise ValueError(f"TabletopConfig.{name}={(lo, hi)}: expected 0 <= min <= max <= 8")
        if not 0.05 <= self.spacing <= 0.3:
            raise ValueError(f"TabletopConfig.spacing={self.spacing}: expected 0.05..0.3 m")
        lo, hi = self.view_distance
        if not 0.2 <= lo <= hi <= 2.0:
            raise ValueError(f"TabletopConfig.view_distance={self.view_distance}: expected 0.2 <= min <= max <= 2.0 m")
        lo, hi = self.view_elevation_deg
        if not 5.0 <= lo <= hi <= 85.0:
            raise ValueError(f"TabletopConfig.view_elevation_deg={self.view_elevation_deg}: expected 5..85")
        if not 0.0 <= self.min_clearance <= 1.0:
            raise ValueError(f"TabletopConfig.min_clearance={self.min_clearance}: expected 0..1 m")
        if not 1 <= self.n_views <= 32:
            raise ValueError(f"TabletopConfig.n_views={self.n_views}: expected 1..32")
        if not 3.0 <= self.room_size[0] <= self.room_size[1] <= 10.0:
            raise ValueError(f"TabletopConfig.room_size={self.room_size}: expected 3 <= min <= max <= 10 m")
        if self.views not in ("cleargrasp", "orbit"):
            raise ValueError(f"TabletopConfig.views={self.views!r}: expected 'cleargrasp' or 'orbit'")


def _clearance(eye: np.ndarray, p: dict, top: float) -> float:
    """Distance from the eye to the surface of an upright glassware cylinder (m)."""
    z = min(max(eye[2], top), top + p["height"])
    return math.hypot(math.hypot(eye[0] - p["x"], eye[1] - p["y"]), eye[2] - z) - p["radius"]


def _views(b: Builder, cfg: TabletopConfig, items: list[dict], top: float) -> tuple[list[np.ndarray], list]:
    """Views looking down at a group of glassware, orbiting the table; the eye keeps
    `min_clearance` from every object and 0.3-1.3 m from the glassware centroid."""
    centroid = np.array([np.mean([p["x"] for p in items]), np.mean([p["y"] for p in items]), top + 0.07])
    az0 = b.uniform(0.0, math.pi / 4)
    views, values = [], []
    for k in range(cfg.n_views):
        best = None
        for _ in range(100):
            item = items[int(b.rng.integers(len(items)))]
            a = b.uniform(0.0, 0.6)
            target = np.array([(1 - a) * item["x"] + a * centroid[0], (1 - a) * item["y"] + a * centroid[1],
                               top + 0.07])
            d, el = b.uniform(*cfg.view_distance), math.radians(b.uniform(*cfg.view_elevation_deg))
            az = az0 + 2 * math.pi * k / cfg.n_views + b.uniform(-0.3, 0.3)
            eye = target + d * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
            if not 0.3 <= np.linalg.norm(eye - centroid) <= 1.3:
                continue
            clear = min(_clearance(eye, p, top) for p in items)
            if best is None or clear > best[0]:
                best = (clear, eye, target, {"distance": d, "elevation": round(el, 4), "azimuth": round(az, 4)})
            if clear >= cfg.min_clearance:
                break
        if best is None:  # fall back to aiming at the centroid, always within range
            d = b.uniform(max(0.3, cfg.view_distance[0]), min(1.3, cfg.view_distance[1]))
            eye = centroid + d * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
            best = (0.0, eye, centroid, {"distance": d, "elevation": round(el, 4), "azimuth": round(az, 4)})
        views.append(look_at(best[1], best[2]))
        values.append(best[3])
    return views, values


def tabletop_scene(seed: int, cfg: TabletopConfig = TabletopConfig()) -> World:
    """A dining-room table with glassware; views look down at it from 0.3-1.3 m."""
    b = Builder(np.random.default_rng(seed), cfg.appearance)
    L, W, H = b.uniform(*cfg.room_size), b.uniform(*cfg.room_size), b.uniform(2.5, 2.8)
    mats = room_materials(b, "room")
    room_shell(b, "room", 0.0, L, 0.0, W, H, mats["wall"], mats["floor"], mats["ceiling"])
    b.lights(0.8, L - 0.8, 0.8, W - 0.8, H, max_lights=2)
    tx, ty = b.uniform(L / 2 - 0.3, L / 2 + 0.3), b.uniform(W / 2 - 0.3, W / 2 + 0.3)
    hx, hy, th = b.uniform(0.55, 0.8), b.uniform(0.4, 0.5), b.uniform(0.72, 0.78)
    top = table(b, "table0", tx, ty, 0.0, hx, hy, th, b.textured("table0_top", "checker", 4.0),
                b.plain("table0_legs"))
    b.spot("focus", (tx + b.uniform(-0.5, 0.5), ty + b.uniform(-0.5, 0.5), H - 0.2), (tx, ty, top))
    counts = {"cup": int(b.rng.integers(cfg.cups[0], cfg.cups[1] + 1)),
              "wine_glass": int(b.rng.integers(cfg.wine_glasses[0], cfg.wine_glasses[1] + 1)),
              "bottle": int(b.rng.integers(cfg.bottles[0], cfg.bottles[1] + 1))}
    items = place_glassware(b, "glass", (tx, ty), (hx - 0.05, hy - 0.05), top, counts, cfg.spacing)
    # background dressing: chairs at the table, a cabinet and a mirror or metal bin at the walls
    for k, (dx, yaw) in enumerate(((-(hx + 0.3), 0.0), (hx + 0.3, math.pi))):
        if b.rng.random() < 0.7:
            chair(b, f"chair{k}", tx + dx, ty + b.uniform(-0.2, 0.2), yaw, b.plain(f"chair{k}_mat"))
    cabinet(b, "cabinet0", b.uniform(1.0, L - 1.0), W - 0.26, 0.0, b.uniform(0.4, 0.8), 0.25,
            b.uniform(0.8, 2.0), b.textured("cabinet0_wood", "flat"))
    extra = "mirror" if b.rng.random() < 0.5 else "metal"
    if extra == "mirror":
        mirror_panel(b, "mirror0", (0.0, b.uniform(1.0, W - 1.0)), (1.0, 0.0), b.uniform(0.6, 1.2), 0.6, 1.9)
    else:
        metal_object(b, "metal0", 0.3, b.uniform(0.5, W - 0.5), "bin")
    layout = {"L": L, "W": W, "H": H, "table": {"x": tx, "y": ty, "hx": hx, "hy": hy, "top": top},
              "counts": counts, "glassware": items, "extra": extra}
    if cfg.views == "orbit":
        def views(model):  # the occlusion test needs the compiled model
            poses, layout["views"] = orbit_views(model, cfg.orbit, b.rng, items, top, (0.0, L, 0.0, W))
            return poses

        return finish_world(b, "tabletop_orbit", seed, views, layout)
    views, layout["views"] = _views(b, cfg, items, top)
    return finish_world(b, "tabletop_glassware", seed, views, layout)


# The paper's object-centric optical subset: glassware only, a room large enough
# for the 2 m orbit, 8 orbit views.
OBJECT_CENTRIC = TabletopConfig(bottles=(0, 0), room_size=(6.0, 7.0), views="orbit")
