"""How a depth sensor's returns from glass change with range: the parametric model
(with any edge fading, `glass_edge_range` / `glass_edge_falloff`) beside the
physically based sensor.

The real D435 frames (`optigeo calibrate-real`) hold glass at 0.3-1.3 m only, so
they leave free how the edge terms behave farther out, where a robot first sees a
door, a partition or a glass table. Here the robot camera approaches the first
glass obstacle of each study scene; every glass pixel is binned by its depth and
counted as a return "on" the glass (within 5% of its depth) or "near" it (within
0.25 m: close enough to mark the costmap at the obstacle), separately on the
pane's edge (<= 4 px from a non-glass pixel) and inside it. Only glass pixels
whose background is farther than both tolerances count, so a return there is the
glass seen, never the floor or a wall just behind the pane.

`pane_returns` pools the same views of the glass door by camera distance, for the
returns from inside a pane (`optigeo calibrate-sensor` prints it).
"""

from __future__ import annotations

import itertools
import math
from typing import Mapping, NamedTuple, Sequence

import mujoco
import numpy as np
from scipy.ndimage import distance_transform_edt

from sim.render import MujocoRenderer
from sim.sensors import DepthSensor
from sim.sensors.active_stereo import ActiveStereoSensor
from worlds import STUDY_WORLDS, build_world
from worlds.optics import CLASS_INDEX

EDGE_PX = 4  # glass pixels this close to a non-glass pixel count as the pane's edge
ON_GLASS = 0.05  # a return within 5% of the glass depth is "the glass itself"
NEAR_M = 0.25  # a return within this of the glass marks the costmap at the glass

DISTANCES = (0.8, 1.2, 1.6, 2.0, 2.5, 3.0, 3.5)  # m from the camera to the first glass obstacle
DEPTH_BINS = (0.5, 1.0, 1.3, 1.6, 2.0, 2.5, 3.0, 4.0)  # m, glass depth
GROUPS = ("edge", "interior")
MEASURES = ("on", "near")
_NOISE_TAG, _PBR_TAG = 0xED6E, 0xED6F


class View(NamedTuple):
    """One approach view: the MuJoCo frame, the mask of the glass pixels counted (those
    with a far background), the physically based sensor's depth on them, their
    depth-bin index (-1 outside the bins) and their edge flags."""

    scene: str
    seed: int
    distance: float
    frame: object
    pbr_depth: np.ndarray
    glass: np.ndarray
    bin_index: np.ndarray
    edge: np.ndarray


def far_background(frame, transparent: np.ndarray) -> np.ndarray:
    """Glass pixels whose background lies farther behind than both tolerances: a return
    there at the glass depth is the glass seen, not a leak to the floor or a wall just
    behind the pane."""
    z = frame.depth
    with np.errstate(invalid="ignore"):
        return transparent & (frame.depth_behind > z + np.maximum(NEAR_M, ON_GLASS * z))


def _first_glass_x(world) -> float:
    """x of the near face of the scene's first glass obstacle (the route runs along +x)."""
    layout = world.params["layout"]
    if world.name == "glass_door":
        return layout["divider_x"]
    if world.name == "glass_partition":
        return layout["partition_x"]
    first = layout["obstacles"][0]
    return first["x"] - first["hx"]


def _inside_obstacle(world, x: float, y: float, margin: float = 0.1) -> bool:
    return any(abs(x - o["x"]) < o["hx"] + margin and abs(y - o["y"]) < o["hy"] + margin
               for o in world.params["layout"].get("obstacles", []))


def render_views(scenes: Sequence[str], seeds: Sequence[int], pbr_cfg, camera,
                 distances: Sequence[float] = DISTANCES) -> list[View]:
    """The robot camera (views[0], facing +x) moved to each distance before the first
    glass obstacle, rendered with MuJoCo and measured with the physically based sensor.
    Poses inside a glass case or table, or closer than 0.3 m to the back wall, are skipped."""
    pbr = ActiveStereoSensor(pbr_cfg)
    views = []
    unknown = sorted(set(scenes) - set(STUDY_WORLDS))
    if unknown:
        raise ValueError(f"scenes {unknown}: expected some of the study scenes {list(STUDY_WORLDS)}")
    for scene, seed in itertools.product(scenes, seeds):
        world = build_world(scene, seed)
        data = mujoco.MjData(world.model)
        mujoco.mj_forward(world.model, data)
        renderer = MujocoRenderer(world.model, camera)
        try:
            for dist in distances:
                T = world.views[0].copy()
                T[0, 3] = _first_glass_x(world) - dist
                if T[0, 3] < 0.3 or _inside_obstacle(world, T[0, 3], T[1, 3]):
                    continue
                frame = renderer.render(data, T)
                transparent = frame.classes == CLASS_INDEX["transparent"]
                glass = far_background(frame, transparent)
                rng = np.random.default_rng([seed, int(round(dist * 1000)), _PBR_TAG])
                views.append(View(scene, seed, dist, frame,
                                  pbr.measure_scene(world.model, data, T, camera, rng)[glass], glass,
                                  np.digitize(frame.depth[glass], DEPTH_BINS) - 1,
                                  distance_transform_edt(transparent)[glass] <= EDGE_PX))
        finally:
            renderer.close()
    return views


def parametric_depths(cfg, views: Sequence[View]) -> list[np.ndarray]:
    """The parametric sensor's depth on each view's glass pixels, noise seed fixed per view."""
    sensor = DepthSensor(cfg)
    return [sensor.measure(v.frame, np.random.default_rng([v.seed, int(round(v.distance * 1000)), _NOISE_TAG]))
            [v.glass] for v in views]


def _hits(view: View, depth: np.ndarray) -> dict[str, np.ndarray]:
    """measure -> which of the view's counted glass pixels return on / near the glass."""
    z = view.frame.depth[view.glass]
    err = np.abs(depth - z)
    return {"on": (depth > 0) & (err < ON_GLASS * z), "near": (depth > 0) & (err < NEAR_M)}


def return_table(views: Sequence[View], depths: Sequence[np.ndarray]) -> dict[tuple, tuple[float, int]]:
    """(scene, bin index, group, measure) -> (% of that cell's glass pixels, pixel count)."""
    sums: dict[tuple, np.ndarray] = {}
    for v, d in zip(views, depths):
        hit = _hits(v, d)
        for group, member in (("edge", v.edge), ("interior", ~v.edge)):
            for b in range(len(DEPTH_BINS) - 1):
                cell = member & (v.bin_index == b)
                n = int(cell.sum())
                if n == 0:
                    continue
                for measure in MEASURES:
                    c = sums.setdefault((v.scene, b, group, measure), np.zeros(2))
                    c += [hit[measure][cell].sum(), n]
    return {k: (100.0 * c[0] / c[1], int(c[1])) for k, c in sums.items()}


def format_table(tables: dict[str, dict], scenes: Sequence[str]) -> str:
    """Per scene and depth bin, each sensor's on / near rates on edge and interior pixels;
    sensors are numbered columns, named in the legend."""
    names = list(tables)
    legend = ", ".join(f"({k + 1}) {n}" for k, n in enumerate(names))
    head = "  ".join(f"{'(' + str(k + 1) + ') on/near':<15}" for k in range(len(names)))
    lines = [f"returns on the glass (within {ON_GLASS:.0%}) / near it (within {NEAR_M} m), % of the glass pixels "
             f"with a far background; edge = <= {EDGE_PX} px from the glass's border. {legend}",
             f"  {'scene':<16}{'depth m':>9} {'group':>9} {'pixels':>7}  {head}"]
    reference = tables[names[0]]
    for scene in scenes:
        for b in range(len(DEPTH_BINS) - 1):
            for group in GROUPS:
                key = (scene, b, group, "on")
                if key not in reference:
                    continue
                cells = [f"{tables[n].get(key, (math.nan, 0))[0]:>5.1f}/"
                         f"{tables[n].get(key[:3] + ('near',), (math.nan, 0))[0]:<9.1f}" for n in names]
                lines.append(f"  {scene:<16}{DEPTH_BINS[b]:>4.1f}-{DEPTH_BINS[b + 1]:<4.1f} {group:>9} "
                             f"{reference[key][1]:>7}  " + "  ".join(cells))
    return "\n".join(lines)


def pane_returns(parametric: Mapping[str, object], pbr_cfg, seeds: Sequence[int], camera,
                 distances: Sequence[float] = (2.0, 1.2)) -> dict[tuple[str, float], tuple[float, float]]:
    """(sensor name, camera distance) -> (% of edge, % of interior glass pixels returning the
    glass depth), on `glass_door` approach views pooled over `seeds`.

    `parametric` maps names to parametric `SensorConfig`s; the physically based sensor
    is named by its preset. This isolates the term a closed door hinges on: returns
    from inside a pane.
    """
    views = render_views(["glass_door"], seeds, pbr_cfg, camera, distances)
    depths = {pbr_cfg.preset: [v.pbr_depth for v in views]}
    depths.update({name: parametric_depths(cfg, views) for name, cfg in parametric.items()})
    out = {}
    for name, per_view in depths.items():
        for dist in distances:
            c = np.zeros(4)
            for v, d in zip(views, per_view):
                if v.distance == dist:
                    on = _hits(v, d)["on"]
                    c += [(on & v.edge).sum(), v.edge.sum(), (on & ~v.edge).sum(), (~v.edge).sum()]
            out[(name, dist)] = (100.0 * c[0] / max(c[1], 1), 100.0 * c[2] / max(c[3], 1))
    return out


def format_pane_returns(table: dict[tuple[str, float], tuple[float, float]], seeds: Sequence[int]) -> str:
    lines = [f"glass_door seeds {seeds[0]}-{seeds[-1]}, robot camera facing the door: returns at the glass depth "
             f"(within {ON_GLASS:.0%}) on edge glass pixels (<= {EDGE_PX} px from the pane's border) and inside, "
             "glass pixels with a far background",
             f"  {'sensor':<34}{'distance':>9}{'edge':>9}{'interior':>10}"]
    for (name, dist), (edge, interior) in sorted(table.items(), key=lambda kv: (-kv[0][1], kv[0][0])):
        lines.append(f"  {name:<34}{dist:>8.1f}m{edge:>8.1f}%{interior:>9.2f}%")
    return "\n".join(lines)
