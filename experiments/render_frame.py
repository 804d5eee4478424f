"""Render one frame of a world (RGB, truth, masks, simulated sensor) to the frame format."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from experiments.io import ensure_writable_dir


def sensor_rng(seed: int, frame: int = 0) -> np.random.Generator:
    """The sensor's noise stream for one frame, independent of the world's stream."""
    return np.random.default_rng([seed, frame, 0x5E45])


def render_world_frame(world_name: str, seed: int, out: str | Path, sensor: str | None = "d435",
                       size: tuple[int, int] = (424, 240), view: int = 0,
                       sensor_overrides: dict | None = None) -> Path:
    """Build a world, render `views[view]`, simulate `sensor`, write the frame folder `out`.

    Every input is validated before anything is written; the folder appears whole
    or not at all.
    """
    import mujoco

    from optigeo.frames import write_frame
    from sim.camera import CameraSpec
    from sim.render import MujocoRenderer
    from sim.sensors import DepthSensor, sensor_config
    from worlds import build_world

    from experiments.preview import preview_png

    camera = CameraSpec(*size)
    cfg = sensor_config(sensor, **(sensor_overrides or {})) if sensor else None
    out = Path(out)
    ensure_writable_dir(out.parent)
    world = build_world(world_name, seed)
    if not 0 <= view < len(world.views):
        raise ValueError(f"view {view} out of range: world {world_name!r} has {len(world.views)} views")
    data = mujoco.MjData(world.model)
    mujoco.mj_forward(world.model, data)
    renderer = MujocoRenderer(world.model, camera)
    try:
        frame = renderer.render(data, world.views[view])
    finally:
        renderer.close()
    sensor_depth = DepthSensor(cfg).measure(frame, sensor_rng(seed, view)) if cfg else None
    masks = frame.masks()
    meta = {
        "world": world_name,
        "seed": seed,
        "view": view,
        "renderer": "mujoco",
        "sensor": cfg.to_dict() if cfg else None,
        "label_type": "synthetic",
        "world_params": world.params,
    }
    title = f"{world_name} seed {seed} view {view} - sensor {sensor or 'none'}"
    preview = preview_png(frame.rgb, frame.depth, sensor_depth, masks, title)
    return write_frame(out, frame.rgb, frame.depth, frame.K, meta, sensor_depth=sensor_depth, masks=masks,
                       world_xml=world.xml, T_world_cam=frame.T_world_cam,
                       extra_files={"preview.png": preview})
