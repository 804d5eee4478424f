"""Orbit views of a tabletop (the paper's object-centric recipe, suppl. "Targeted
Data Generation Details"): 8 cameras on a circle around the glassware, orbit
radius 1.2-2.0 m, eye 0.3-0.6 m above the table top, orbit start 0-45 deg then
evenly spaced, each with its own focal length of 23.44-32.11 mm on a 24 x 18 mm
sensor (about 1000-1370 px at 1024 x 768).

"Distance" is read as the horizontal orbit radius, measured from the glassware
group's centre: the paper samples distance, height and orbit angle separately,
i.e. cylindrical coordinates around the table.

A view is kept when enough of the glassware is in frame and unoccluded (the
rule is `OrbitConfig.min_visible`, checked with geometry and `mj_ray` only, so
it is cheap, exact and independent of the image size); a rejected slot draws a
replacement (new radius, height, focal length and an azimuth jitter within the
slot) until one passes, so a scene always yields `n_views` views.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from worlds.geometry import look_at
from worlds.optics import CLASS_INDEX, GROUP_ROBOT, geom_classes

SENSOR_MM = (24.0, 18.0)  # the paper's sensor model: 4:3


@dataclass(frozen=True)
class OrbitConfig:
    """Orbit view ranges (uniform draws).

    n_views: views per scene, evenly spaced in azimuth after the start angle.
    radius: horizontal eye distance from the glassware centre (m).
    height: eye height above the table top (m).
    start_deg: orbit start angle (degrees).
    focal_mm: focal length on the 24 x 18 mm sensor (mm).
    min_visible: smallest fraction of the glassware objects that must be in
        frame (the whole bounding box projects inside the 4:3 image) and
        unoccluded (the ray from the eye to the object's axis at 60% of its
        height first hits glass) for a view to be kept.
    max_tries: candidates per view slot before giving up on the scene.
    """

    n_views: int = 8
    radius: tuple[float, float] = (1.2, 2.0)
    height: tuple[float, float] = (0.3, 0.6)
    start_deg: tuple[float, float] = (0.0, 45.0)
    focal_mm: tuple[float, float] = (23.44, 32.11)
    min_visible: float = 0.75
    max_tries: int = 64

    def __post_init__(self) -> None:
        checks = (("radius", self.radius, 0.3, 5.0), ("height", self.height, 0.0, 2.0),
                  ("start_deg", self.start_deg, 0.0, 360.0), ("focal_mm", self.focal_mm, 5.0, 200.0))
        for name, (lo, hi), a, b in checks:
            if not a <= lo <= hi <= b:
                raise ValueError(f"OrbitConfig.{name}={(lo, hi)}: expected {a} <= min <= max <= {b}")
        if not 1 <= self.n_views <= 64:
            raise ValueError(f"OrbitConfig.n_views={self.n_views}: expected 1..64")
        if not 0.0 < self.min_visible <= 1.0:
            raise ValueError(f"OrbitConfig.min_visible={self.min_visible}: expected 0 < value <= 1")
        if not 1 <= self.max_tries <= 10_000:
            raise ValueError(f"OrbitConfig.max_tries={self.max_tries}: expected 1..10000")


def focal_px(focal_mm: float, width: int, height: int) -> float:
    """Focal length in pixels of `focal_mm` on the 24 x 18 mm sensor, fitted to the
    image's larger side (Blender's "auto" sensor fit): f_mm / 24 * max(W, H)."""
    return focal_mm / SENSOR_MM[0] * max(width, height)


def fovy_deg(focal_mm: float, width: int, height: int) -> float:
    """Vertical field of view (degrees) of `focal_mm` at this image size."""
    return math.degrees(2.0 * math.atan(height / 2.0 / focal_px(focal_mm, width, height)))


def _box_corners(p: dict, top: float) -> np.ndarray:
    """(8, 3) corners of an upright object's bounding box."""
    xs = (p["x"] - p["radius"], p["x"] + p["radius"])
    ys = (p["y"] - p["radius"], p["y"] + p["radius"])
    zs = (top, top + p["height"])
    return np.array([(x, y, z) for x in xs for y in ys for z in zs])


def visible_objects(model: mujoco.MjModel, data: mujoco.MjData, T_world_cam: np.ndarray, focal_mm: float,
                    items: list[dict], top: float) -> int:
    """How many glassware `items` are in frame and unoccluded from this camera.

    In frame: every bounding-box corner lies in front of the camera and projects
    inside a 4:3 image with the focal length `focal_mm` on the 24 x 18 mm sensor.
    Unoccluded: the first geom hit by the ray from the eye to the object's axis at
    60% of its height is transparent (this object or other glass in front of it).
    """
    R, eye = T_world_cam[:3, :3], T_world_cam[:3, 3]
    fx = focal_mm / SENSOR_MM[0]  # in image widths
    fy = focal_mm / SENSOR_MM[1]  # in image heights
    classes = geom_classes(model)
    groups = np.ones(6, np.uint8)
    groups[GROUP_ROBOT] = 0
    gid = np.zeros(1, np.int32)
    count = 0
    for p in items:
        cam = (_box_corners(p, top) - eye) @ R
        if np.any(cam[:, 2] <= 0.05):
            continue
        u = fx * cam[:, 0] / cam[:, 2] + 0.5
        v = fy * cam[:, 1] / cam[:, 2] + 0.5
        if u.min() < 0.0 or u.max() > 1.0 or v.min() < 0.0 or v.max() > 1.0:
            continue
        aim = np.array([p["x"], p["y"], top + 0.6 * p["height"]]) - eye
        dist = mujoco.mj_ray(model, data, eye, aim / np.linalg.norm(aim), groups, 1, -1, gid)
        if dist >= 0 and classes[gid[0]] == CLASS_INDEX["transparent"]:
            count += 1
    return count


def orbit_views(model: mujoco.MjModel, cfg: OrbitConfig, rng: np.random.Generator, items: list[dict],
                top: float, bounds: tuple[float, float, float, float]) -> tuple[list[np.ndarray], list[dict]]:
    """Sample `cfg.n_views` orbit views of the glassware that pass the visibility rule.

    Args:
        model: the compiled world (for the occlusion rays).
        rng: the only source of randomness (the world's).
        items: glassware dicts (x, y, radius, height), standing on the table top.
        top: table top height (m).
        bounds: (xmin, xmax, ymin, ymax) of the room; eyes stay 0.3 m inside.

    Returns:
        (poses T_world_cam, per-view params: radius, height, azimuth_deg,
        focal_mm, visible, tries), in slot order.

    Raises:
        ValueError: a slot found no passing view in `cfg.max_tries` candidates.
    """
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    cx = float(np.mean([min(p["x"] for p in items), max(p["x"] for p in items)]))
    cy = float(np.mean([min(p["y"] for p in items), max(p["y"] for p in items)]))
    target = np.array([cx, cy, top + 0.5 * float(np.mean([p["height"] for p in items]))])
    need = math.ceil(cfg.min_visible * len(items) - 1e-9)
    start = float(rng.uniform(*cfg.start_deg))
    step = 360.0 / cfg.n_views
    poses, values = [], []
    for k in range(cfg.n_views):
        for tries in range(1, cfg.max_tries + 1):
            jitter = 0.0 if tries == 1 else float(rng.uniform(-step / 4, step / 4))
            az = start + k * step + jitter
            r, h, f = (float(rng.uniform(*cfg.radius)), float(rng.uniform(*cfg.height)),
                       float(rng.uniform(*cfg.focal_mm)))
            eye = np.array([cx + r * math.cos(math.radians(az)), cy + r * math.sin(math.radians(az)), top + h])
            if not (bounds[0] + 0.3 <= eye[0] <= bounds[1] - 0.3 and bounds[2] + 0.3 <= eye[1] <= bounds[3] - 0.3):
                continue
            T = look_at(eye, target)
            seen = visible_objects(model, data, T, f, items, top)
            if seen >= need:
                break
        else:
            raise ValueError(f"orbit_views: view slot {k} found no view with >= {need} of {len(items)} "
                             f"objects visible in {cfg.max_tries} tries")
        poses.append(T)
        values.append({"radius": r, "height": h, "azimuth_deg": az, "start_deg": start, "focal_mm": f,
                       "visible": seen, "objects": len(items), "tries": tries})
    return poses, values
