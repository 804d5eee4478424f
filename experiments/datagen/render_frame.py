"""Render one frame of a world (RGB, truth, masks, simulated sensor) to the frame format."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np

from experiments.io import ensure_writable_dir

RendererName = Literal["mujoco", "mitsuba"]
DEFAULT_SPP = 64  # Mitsuba samples per pixel when none is given


def _mujoco_renderer(model, camera, spp: int | None, seed: int):
    from sim.render import MujocoRenderer

    return MujocoRenderer(model, camera), {}


def _mitsuba_renderer(model, camera, spp: int | None, seed: int):
    from sim.mitsuba.render import MitsubaRenderer

    r = MitsubaRenderer(model, camera, spp=DEFAULT_SPP if spp is None else spp, seed=seed)
    return r, {"spp": r.spp, "variant": r.variant}


# renderer name -> factory(model, camera, spp, seed) -> (renderer, extra meta)
RENDERERS = {"mujoco": _mujoco_renderer, "mitsuba": _mitsuba_renderer}


def check_renderer(renderer: str, spp: int | None) -> None:
    """ValueError for an unknown renderer, or an spp that is out of range or given
    to a renderer that takes none."""
    if renderer not in RENDERERS:
        raise ValueError(f"unknown renderer {renderer!r}; expected one of {sorted(RENDERERS)}")
    if renderer == "mitsuba":
        import importlib.util

        from sim.mitsuba.scene import PBR_HINT

        if importlib.util.find_spec("mitsuba") is None:
            raise ValueError(f"renderer 'mitsuba' needs mitsuba and drjit; {PBR_HINT}")
    if spp is None:
        return
    if renderer != "mitsuba":
        raise ValueError(f"spp={spp} (--spp) applies to the mitsuba renderer only, not {renderer!r}")
    from sim.mitsuba.render import check_spp

    check_spp(spp)


def sensor_rng(seed: int, frame: int = 0) -> np.random.Generator:
    """The sensor's noise stream for one frame, independent of the world's stream."""
    return np.random.default_rng([seed, frame, 0x5E45])


def render_world_frame(world_name: str, seed: int, out: str | Path, sensor: str | None = "d435",
                       size: tuple[int, int] = (424, 240), view: int = 0,
                       sensor_overrides: dict | None = None, renderer: RendererName = "mujoco",
                       spp: int | None = None) -> Path:
    """Build a world, render `views[view]`, simulate `sensor`, write the frame folder `out`.

    `renderer` is "mujoco" (raster) or "mitsuba" (path tracer, `spp` samples per
    pixel, default DEFAULT_SPP; meta.json records spp and the Mitsuba variant).
    Every input is validated before anything is written; the folder appears whole
    or not at all.
    """
    import mujoco

    from optigeo.frames import write_frame
    from sim.camera import CameraSpec
    from sim.sensors import any_sensor_config, make_sensor
    from worlds import build_world

    from experiments.datagen.preview import preview_png

    check_renderer(renderer, spp)
    camera = CameraSpec(*size)
    cfg = any_sensor_config(sensor, **(sensor_overrides or {})) if sensor else None
    out = Path(out)
    ensure_writable_dir(out.parent)
    world = build_world(world_name, seed)
    if not 0 <= view < len(world.views):
        raise ValueError(f"view {view} out of range: world {world_name!r} has {len(world.views)} views")
    data = mujoco.MjData(world.model)
    mujoco.mj_forward(world.model, data)
    backend, renderer_meta = RENDERERS[renderer](world.model, camera, spp, seed)
    try:
        frame = backend.render(data, world.views[view])
    finally:
        backend.close()
    sensor_depth = None
    if cfg:
        sensor_depth = make_sensor(cfg).measure_in_scene(frame, world.model, data, camera, sensor_rng(seed, view))
    masks = frame.masks()
    meta = {
        "world": world_name,
        "seed": seed,
        "view": view,
        "renderer": renderer,
        **renderer_meta,
        "sensor": cfg.to_dict() if cfg else None,
        "label_type": "synthetic",
        "world_params": world.params,
    }
    title = f"{world_name} seed {seed} view {view} - sensor {sensor or 'none'}"
    preview = preview_png(frame.rgb, frame.depth, sensor_depth, masks, title)
    return write_frame(out, frame.rgb, frame.depth, frame.K, meta, sensor_depth=sensor_depth, masks=masks,
                       world_xml=world.xml, T_world_cam=frame.T_world_cam,
                       extra_files={"preview.png": preview})
