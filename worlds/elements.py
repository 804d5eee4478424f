"""Architectural building blocks: room shells, walls with openings, glass doors,
glass partitions and mirror panels. Every function adds named, classed geoms
through a `worlds.builder.Builder` and returns the values it chose (JSON-ready).

Walls run along a straight line from p0 to p1 (floor coordinates, metres);
openings are given by their centre distance `s` from p0, width and top height.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from worlds.builder import Builder
from worlds.geometry import facing_quat


def _along(p0, p1) -> tuple[np.ndarray, np.ndarray, float, float]:
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    length = float(np.linalg.norm(p1 - p0))
    t = (p1 - p0) / length
    return p0, t, length, math.atan2(t[1], t[0])


def wall(b: Builder, name: str, p0: Sequence[float], p1: Sequence[float], height: float,
         material: str, thickness: float = 0.1,
         openings: Sequence[tuple[float, float, float]] = ()) -> None:
    """Opaque wall from p0 to p1 with openings (s_centre, width, top) cut out.

    Each solid stretch is `name/seg<k>`; the wall above an opening is `name/header<k>`.
    """
    p0, t, length, yaw = _along(p0, p1)
    cuts = sorted((s - w / 2, s + w / 2, top) for s, w, top in openings)
    edges = [0.0] + [v for a, c, _ in cuts for v in (a, c)] + [length]
    for k in range(0, len(edges), 2):
        a, c = max(edges[k], 0.0), min(edges[k + 1], length)
        if c - a > 1e-3:
            mid = p0 + t * (a + c) / 2
            b.box(f"{name}/seg{k // 2}", (mid[0], mid[1], height / 2), ((c - a) / 2, thickness / 2, height / 2),
                  "opaque", material, yaw=yaw)
    for k, (a, c, top) in enumerate(cuts):
        if height - top > 1e-3:
            mid = p0 + t * (a + c) / 2
            b.box(f"{name}/header{k}", (mid[0], mid[1], (top + height) / 2),
                  ((c - a) / 2, thickness / 2, (height - top) / 2), "opaque", material, yaw=yaw)


def room_shell(b: Builder, name: str, x0: float, x1: float, y0: float, y1: float, height: float,
               wall_mat: str, floor_mat: str, ceiling_mat: str | None = None, thickness: float = 0.1,
               openings: dict[str, list[tuple[float, float, float]]] | None = None) -> None:
    """Floor, optional ceiling and four walls around the free interior [x0,x1] x [y0,y1].

    `openings` maps a side ("south" y=y0, "north" y=y1, "west" x=x0, "east" x=x1)
    to (s, width, top) tuples, s measured from the side's lower coordinate.
    """
    openings = openings or {}
    h = thickness / 2
    cx, cy, hx, hy = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2 + thickness, (y1 - y0) / 2 + thickness
    b.box(f"{name}/floor", (cx, cy, -0.05), (hx, hy, 0.05), "opaque", floor_mat)
    if ceiling_mat is not None:
        b.box(f"{name}/ceiling", (cx, cy, height + 0.05), (hx, hy, 0.05), "opaque", ceiling_mat)
    sides = {"south": ((x0 - thickness, y0 - h), (x1 + thickness, y0 - h), thickness),
             "north": ((x0 - thickness, y1 + h), (x1 + thickness, y1 + h), thickness),
             "west": ((x0 - h, y0), (x0 - h, y1), 0.0), "east": ((x1 + h, y0), (x1 + h, y1), 0.0)}
    for side, (p0, p1, offset) in sides.items():
        ops = [(s + offset, w, top) for s, w, top in openings.get(side, [])]
        wall(b, f"{name}_{side}", p0, p1, height, wall_mat, thickness, ops)


def glass_door(b: Builder, name: str, p0: Sequence[float], p1: Sequence[float], s: float,
               opening_width: float, opening_height: float = 2.1, wall_thickness: float = 0.1,
               open_angle: float = 0.0, framed: bool = False, decals: int = 0,
               frame_material: str | None = None) -> dict:
    """Glass door in a wall opening (cut the opening with `wall` first).

    Adds the door frame (`name/frame_left`, `frame_right`, `frame_top`, opaque),
    the glass leaf (`name/pane`, transparent), a metal handle on both faces
    (`name/handle_a`, `handle_b`, specular), an optional leaf frame (stiles and
    rails) and `decals` opaque stickers at 1.0-1.6 m. `open_angle` = 0 is closed;
    the leaf swings about its hinge at the p0-side jamb.

    Returns:
        The chosen values (leaf width, thickness, angle, framed, decal count).
    """
    p0, t, _, yaw = _along(p0, p1)
    fw, gap, thick = 0.05, 0.004, b.uniform(0.008, 0.012)
    fmat = frame_material or b.plain(f"{name}_frame", b.colour(0.1, 0.5))
    centre = p0 + t * s
    for side, sign in (("left", -1), ("right", 1)):
        c = centre + t * sign * (opening_width / 2 - fw / 2)
        b.box(f"{name}/frame_{side}", (c[0], c[1], opening_height / 2),
              (fw / 2, wall_thickness / 2 + 0.02, opening_height / 2), "opaque", fmat, yaw=yaw)
    b.box(f"{name}/frame_top", (centre[0], centre[1], opening_height - fw / 2),
          (opening_width / 2 - fw, wall_thickness / 2 + 0.02, fw / 2), "opaque", fmat, yaw=yaw)
    leaf_w, leaf_h = opening_width - 2 * fw - 2 * gap, opening_height - fw - gap - 0.01
    hinge = centre - t * (opening_width / 2 - fw - gap)
    lyaw = yaw + open_angle
    lt = np.array([math.cos(lyaw), math.sin(lyaw)])
    ln = np.array([-lt[1], lt[0]])

    def leaf_box(part: str, u: float, z: float, hu: float, hz: float, hn: float, cls: str, mat: str,
                 v: float = 0.0) -> None:
        c = hinge + lt * u + ln * v
        b.box(f"{name}/{part}", (c[0], c[1], z), (hu, hn, hz), cls, mat, yaw=lyaw)

    z0 = 0.01  # floor clearance under the leaf
    glass = b.glass(f"{name}_glass")
    metal = b.metal(f"{name}_metal")
    rail = 0.0
    if framed:
        st, rail = 0.05, 0.10
        leaf_box("leaf_stile_hinge", st / 2, z0 + leaf_h / 2, st / 2, leaf_h / 2, 0.02, "specular", metal)
        leaf_box("leaf_stile_lock", leaf_w - st / 2, z0 + leaf_h / 2, st / 2, leaf_h / 2, 0.02, "specular", metal)
        leaf_box("leaf_rail_top", leaf_w / 2, z0 + leaf_h - rail / 2, leaf_w / 2 - st, rail / 2, 0.02,
                 "specular", metal)
        leaf_box("leaf_rail_bottom", leaf_w / 2, z0 + rail / 2, leaf_w / 2 - st, rail / 2, 0.02,
                 "specular", metal)
        leaf_box("pane", leaf_w / 2, z0 + leaf_h / 2, leaf_w / 2 - st, leaf_h / 2 - rail, thick / 2,
                 "transparent", glass)
    else:
        leaf_box("pane", leaf_w / 2, z0 + leaf_h / 2, leaf_w / 2, leaf_h / 2, thick / 2, "transparent", glass)
    hl = b.uniform(0.15, 0.5)
    for part, sign in (("handle_a", 1), ("handle_b", -1)):
        leaf_box(part, leaf_w - 0.09, 1.05, 0.012, hl / 2, 0.012, "specular", metal, v=sign * (thick / 2 + 0.04))
    dmat = b.plain(f"{name}_decal") if decals else None
    decal_vals = []
    for k in range(decals):
        u, z = b.uniform(0.15, leaf_w - 0.15), b.uniform(1.0, 1.6)
        hu, hz = b.uniform(0.03, 0.08), b.uniform(0.02, 0.06)
        leaf_box(f"decal{k}", u, z, hu, hz, 0.0006, "opaque", dmat, v=thick / 2 + 0.0008)
        decal_vals.append([u, z, hu, hz])
    return {"leaf_width": round(leaf_w, 4), "thickness": thick, "open_angle": round(open_angle, 4),
            "framed": framed, "decals": decal_vals, "hinge": [round(float(v), 4) for v in hinge]}


def glass_partition(b: Builder, name: str, p0: Sequence[float], p1: Sequence[float], height: float,
                    n_panes: int, joint: float = 0.0, fittings: bool = True) -> dict:
    """Frameless glass wall of `n_panes` panes from p0 to p1, floor (z = 0.005) to `height`.

    Panes are `name/pane<k>`; optional metal patch fittings near the top
    (`name/fitting<k>`, above 1.9 m so they stay out of the robot's band).
    `joint` is the gap between panes (m); the default 0 abuts them so no ray or
    robot slips through a seam.
    """
    p0, t, length, yaw = _along(p0, p1)
    thick = b.uniform(0.008, 0.012)
    glass = b.glass(f"{name}_glass")
    metal = b.metal(f"{name}_metal") if fittings else None
    pw = (length - joint * (n_panes - 1)) / n_panes
    for k in range(n_panes):
        c = p0 + t * (pw / 2 + k * (pw + joint))
        b.box(f"{name}/pane{k}", (c[0], c[1], 0.005 + (height - 0.005) / 2),
              (pw / 2, thick / 2, (height - 0.005) / 2), "transparent", glass, yaw=yaw)
    if fittings:
        for k in range(n_panes + 1):
            c = p0 + t * min(max(k * (pw + joint) - joint / 2, 0.04), length - 0.04)
            b.box(f"{name}/fitting{k}", (c[0], c[1], height - 0.06), (0.04, thick / 2 + 0.01, 0.03),
                  "specular", metal, yaw=yaw)
    return {"thickness": thick, "n_panes": n_panes, "pane_width": round(pw, 4), "height": height}


def mirror_panel(b: Builder, name: str, centre_xy: Sequence[float], normal_xy: Sequence[float],
                 width: float, z0: float, z1: float, frame: bool = True) -> dict:
    """Wall mirror whose reflective +Z face points along `normal_xy` (into the room).

    `centre_xy` is on the wall face; the glass (`name/glass`, class mirror,
    GROUP_MIRROR) stands 6 mm off it, with an optional opaque bezel
    (`name/frame_*`).
    """
    n = np.asarray(normal_xy, float) / np.linalg.norm(normal_xy)
    quat = facing_quat(n)
    c = np.asarray(centre_xy, float) + n * 0.006
    mat = b.mirror(f"{name}_mirror")
    b.box(f"{name}/glass", (c[0], c[1], (z0 + z1) / 2), (width / 2, (z1 - z0) / 2, 0.005), "mirror", mat, quat=quat)
    if frame:
        fmat = b.plain(f"{name}_frame")
        t = np.array([-n[1], n[0]])
        yaw = math.atan2(t[1], t[0])
        fw = 0.03
        for part, u, z, hu, hz in (("frame_left", -(width / 2 + fw / 2), (z0 + z1) / 2, fw / 2, (z1 - z0) / 2 + fw),
                                   ("frame_right", width / 2 + fw / 2, (z0 + z1) / 2, fw / 2, (z1 - z0) / 2 + fw),
                                   ("frame_top", 0.0, z1 + fw / 2, width / 2, fw / 2),
                                   ("frame_bottom", 0.0, z0 - fw / 2, width / 2, fw / 2)):
            p = c + t * u
            b.box(f"{name}/{part}", (p[0], p[1], z), (hu, 0.012, hz), "opaque", fmat, yaw=yaw)
    return {"centre": [round(float(v), 4) for v in centre_xy], "normal": [round(float(v), 4) for v in n],
            "width": width, "z": [z0, z1]}
