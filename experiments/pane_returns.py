"""Where a depth sensor returns the glass itself on a pane it faces: at the pane's
edges (silhouette, stickers, handle) or inside it. A return inside a pane is what
marks a closed glass door in the costmap, so this compares the parametric model's
term for it (`glass_surface_prob`) with the physically based sensor on the robot's
approach to the study door: the robot camera facing the door from `distances`.
Only glass pixels with a far background count (`far_background`)."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

EDGE_PX = 4  # glass pixels this close to a non-glass pixel count as the pane's edge
ON_GLASS = 0.05  # a return within 5% of the glass depth is "the glass itself"
NEAR_M = 0.25  # a return within this of the glass marks the costmap at the glass


def far_background(frame, transparent: np.ndarray) -> np.ndarray:
    """Glass pixels whose background lies farther behind than both tolerances: a return
    there at the glass depth is the glass seen, not a leak to the floor or a wall just
    behind the pane."""
    z = frame.depth
    with np.errstate(invalid="ignore"):
        return transparent & (frame.depth_behind > z + np.maximum(NEAR_M, ON_GLASS * z))


def pane_returns(sensors: Mapping[str, object], seeds: Sequence[int], distances: Sequence[float] = (2.0, 1.2),
                 camera=None) -> dict[tuple[str, float], tuple[float, float]]:
    """(sensor name, distance) -> (% of edge glass pixels, % of interior glass pixels)
    returning the glass depth, pooled over `glass_door` seeds.

    `sensors` maps a name to a sensor model (`sim.sensors.make_sensor`).
    """
    import mujoco
    from scipy.ndimage import distance_transform_edt

    from sim.camera import CameraSpec
    from sim.render import MujocoRenderer
    from worlds import build_world
    from worlds.optics import CLASS_INDEX

    camera = camera or CameraSpec()
    counts: dict[tuple[str, float], np.ndarray] = {}
    for seed in seeds:
        world = build_world("glass_door", seed)
        data = mujoco.MjData(world.model)
        mujoco.mj_forward(world.model, data)
        renderer = MujocoRenderer(world.model, camera)
        try:
            for dist in distances:
                T = world.views[0].copy()  # the robot camera at the start, facing +x
                T[0, 3] = world.params["layout"]["divider_x"] - dist
                frame = renderer.render(data, T)
                transparent = frame.classes == CLASS_INDEX["transparent"]
                glass = far_background(frame, transparent)
                interior = glass & (distance_transform_edt(transparent) > EDGE_PX)
                edge = glass & ~interior
                for name, sensor in sensors.items():
                    rng = np.random.default_rng([seed, int(dist * 1000), 0x9A7E])
                    depth = sensor.measure_in_scene(frame, world.model, data, camera, rng)
                    on = (depth > 0) & (np.abs(depth - frame.depth) < ON_GLASS * frame.depth)
                    c = counts.setdefault((name, dist), np.zeros(4))
                    c += [(on & edge).sum(), edge.sum(), (on & interior).sum(), interior.sum()]
        finally:
            renderer.close()
    return {k: (100.0 * c[0] / max(c[1], 1), 100.0 * c[2] / max(c[3], 1)) for k, c in counts.items()}


def format_pane_returns(table: dict[tuple[str, float], tuple[float, float]], seeds: Sequence[int]) -> str:
    lines = [f"glass_door seeds {seeds[0]}-{seeds[-1]}, robot camera facing the door: returns at the glass depth "
             f"(within {ON_GLASS:.0%}) on edge glass pixels (<= {EDGE_PX} px from the pane's border) and inside, "
             "glass pixels with a far background",
             f"  {'sensor':<34}{'distance':>9}{'edge':>9}{'interior':>10}"]
    for (name, dist), (edge, interior) in sorted(table.items(), key=lambda kv: (-kv[0][1], kv[0][0])):
        lines.append(f"  {name:<34}{dist:>8.1f}m{edge:>8.1f}%{interior:>9.2f}%")
    return "\n".join(lines)
