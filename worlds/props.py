"""Free-standing objects: glass tables, glass display cases, opaque furniture
distractors and specular metal objects. Positions are floor coordinates (m),
`yaw` in radians; every function returns its footprint half-extent so
generators can keep passages clear.
"""

from __future__ import annotations

import math

import numpy as np

from worlds.builder import Builder
from worlds.geometry import rot2


def _at(x: float, y: float, yaw: float, u: float, v: float) -> tuple[float, float]:
    p = np.array([x, y]) + rot2(yaw) @ np.array([u, v])
    return float(p[0]), float(p[1])


def glass_coffee_table(b: Builder, name: str, x: float, y: float, yaw: float, hx: float, hy: float,
                       height: float) -> float:
    """Waterfall glass table: a glass top on two glass side panels (all transparent).

    Returns the top surface height (m).
    """
    glass = b.glass(f"{name}_glass")
    th = 0.012
    b.box(f"{name}/top", (x, y, height - th / 2), (hx, hy, th / 2), "transparent", glass, yaw=yaw)
    for part, sign in (("side_a", -1), ("side_b", 1)):
        px, py = _at(x, y, yaw, sign * (hx - th / 2), 0.0)
        b.box(f"{name}/{part}", (px, py, (height - th) / 2), (th / 2, hy, (height - th) / 2),
              "transparent", glass, yaw=yaw)
    return height


def glass_display_case(b: Builder, name: str, x: float, y: float, yaw: float, hx: float, hy: float,
                       height: float) -> float:
    """Frameless glass vitrine from the floor: four glass walls, a glass shelf at
    mid height and a glass top. Returns the top height (m)."""
    glass = b.glass(f"{name}_glass")
    th = 0.008
    for part, u, v, su, sv in (("wall_front", 0, -(hy - th / 2), hx, th / 2), ("wall_back", 0, hy - th / 2, hx, th / 2),
                               ("wall_left", -(hx - th / 2), 0, th / 2, hy - th), ("wall_right", hx - th / 2, 0, th / 2, hy - th)):
        px, py = _at(x, y, yaw, u, v)
        b.box(f"{name}/{part}", (px, py, height / 2), (su, sv, height / 2), "transparent", glass, yaw=yaw)
    b.box(f"{name}/top", (x, y, height + th / 2), (hx, hy, th / 2), "transparent", glass, yaw=yaw)
    b.box(f"{name}/shelf", (x, y, height / 2), (hx - th, hy - th, th / 2), "transparent", glass, yaw=yaw)
    return height + th


def table(b: Builder, name: str, x: float, y: float, yaw: float, hx: float, hy: float, height: float,
          top_material: str, leg_material: str, glass_top: bool = False) -> float:
    """Four-legged table, opaque legs, opaque (textured) or glass top. Returns top height."""
    th, leg = 0.04, 0.025
    if glass_top:
        b.box(f"{name}/top", (x, y, height - 0.006), (hx, hy, 0.006), "transparent", b.glass(f"{name}_glass"), yaw=yaw)
        th = 0.012
    else:
        b.box(f"{name}/top", (x, y, height - th / 2), (hx, hy, th / 2), "opaque", top_material, yaw=yaw)
    for k, (su, sv) in enumerate(((-1, -1), (1, -1), (1, 1), (-1, 1))):
        px, py = _at(x, y, yaw, su * (hx - 0.06), sv * (hy - 0.06))
        b.box(f"{name}/leg{k}", (px, py, (height - th) / 2), (leg, leg, (height - th) / 2), "opaque",
              leg_material, yaw=yaw)
    return height


def cabinet(b: Builder, name: str, x: float, y: float, yaw: float, hx: float, hy: float, height: float,
            material: str) -> None:
    """Solid box furniture (cabinet, shelf block, sofa body)."""
    b.box(f"{name}/body", (x, y, height / 2), (hx, hy, height / 2), "opaque", material, yaw=yaw)


def chair(b: Builder, name: str, x: float, y: float, yaw: float, material: str) -> None:
    """Simple chair: seat, backrest and four legs, opaque."""
    s = 0.21
    b.box(f"{name}/seat", (x, y, 0.45), (s, s, 0.02), "opaque", material, yaw=yaw)
    bx, by = _at(x, y, yaw, -s + 0.02, 0.0)
    b.box(f"{name}/back", (bx, by, 0.70), (0.02, s, 0.23), "opaque", material, yaw=yaw)
    for k, (su, sv) in enumerate(((-1, -1), (1, -1), (1, 1), (-1, 1))):
        px, py = _at(x, y, yaw, su * (s - 0.02), sv * (s - 0.02))
        b.box(f"{name}/leg{k}", (px, py, 0.215), (0.015, 0.015, 0.215), "opaque", material, yaw=yaw)


def metal_object(b: Builder, name: str, x: float, y: float, kind: str) -> float:
    """Specular metal object on the floor: "bin" (cylinder), "pole" (thin tall
    cylinder on a base) or "box" (steel cabinet). Returns its footprint radius (m)."""
    mat = b.metal(f"{name}_metal")
    if kind == "bin":
        r, h = b.uniform(0.13, 0.2), b.uniform(0.4, 0.7)
        b.cylinder(f"{name}/body", (x, y, h / 2), r, h / 2, "specular", mat)
        return r
    if kind == "pole":
        h = b.uniform(0.9, 1.1)
        b.cylinder(f"{name}/base", (x, y, 0.01), 0.16, 0.01, "specular", mat)
        b.cylinder(f"{name}/post", (x, y, h / 2), 0.03, h / 2, "specular", mat)
        b.cylinder(f"{name}/cap", (x, y, h + 0.02), 0.04, 0.02, "specular", mat)
        return 0.16
    if kind == "box":
        hx, hy, h = b.uniform(0.2, 0.35), b.uniform(0.2, 0.3), b.uniform(0.8, 1.5)
        b.box(f"{name}/body", (x, y, h / 2), (hx, hy, h / 2), "specular", mat)
        return math.hypot(hx, hy)
    raise ValueError(f"unknown metal object kind {kind!r}; expected one of ['bin', 'pole', 'box']")


METAL_KINDS = ("bin", "pole", "box")
