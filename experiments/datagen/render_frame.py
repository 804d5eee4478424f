"""Render one frame of a world (RGB, truth, masks, simulated sensor) to the frame format."""

from __future__ import annotations

import errno
import json
from pathlib import Path
from typing import Literal

import numpy as np

from experiments.io import MARKER, OutputRefused, claim_output_dir, clean_partial, owned_entries, read_marker

RendererName = Literal["mujoco", "mitsuba"]
DEFAULT_SPP = 64  # Mitsuba samples per pixel when none is given
COMMAND = "render"
# Everything `optigeo render` writes in its frame folder (optigeo.frames + preview + marker)
RENDER_FILES = frozenset({"rgb.png", "depth.npy", "sensor_depth.npy", "masks.npz", "meta.json", "world.xml",
                          "preview.png", MARKER})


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
                       spp: int | None = None, force: bool = False) -> Path:
    """Build a world, render `views[view]`, simulate `sensor`, write the frame folder `out`.

    `renderer` is "mujoco" (raster) or "mitsuba" (path tracer, `spp` samples per
    pixel, default DEFAULT_SPP; meta.json records spp and the Mitsuba variant).
    Every input is validated before anything is written; the folder appears whole
    (with `optigeo render`'s marker) or not at all. `out` must be new or empty; an
    earlier render's folder is replaced only with `force`, and only when it holds
    nothing but what render wrote.

    Raises:
        ValueError: a bad input, or `out` is not render's to write (experiments.io).
        OSError naming `out`: the frame cannot be written (disk full, read-only).
    """
    import mujoco

    from optigeo.frames import write_frame
    from sim.camera import CameraSpec
    from sim.sensors import any_sensor_config, make_sensor
    from worlds import build_world

    from experiments.datagen.preview import preview_png

    out = claim_output_dir(out, COMMAND, force=force)
    if read_marker(out) is not None:
        foreign = [e for e in owned_entries(out) if e not in RENDER_FILES]
        if foreign:
            raise OutputRefused(f"output folder {str(out)!r} holds files `optigeo render` did not write "
                                f"({', '.join(foreign[:5])}); it replaces the whole frame folder, so it is not "
                                "overwritten even with --force: move them or choose another --out")
    check_renderer(renderer, spp)
    camera = CameraSpec(*size)
    cfg = any_sensor_config(sensor, **(sensor_overrides or {})) if sensor else None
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
    marker = (json.dumps({"command": COMMAND}, indent=2, sort_keys=True) + "\n").encode()
    try:
        out.parent.mkdir(parents=True, exist_ok=True)  # only now: every input was valid
        clean_partial(out.parent, [out.name])  # what a killed render left beside the frame
        return write_frame(out, frame.rgb, frame.depth, frame.K, meta, sensor_depth=sensor_depth, masks=masks,
                           world_xml=world.xml, T_world_cam=frame.T_world_cam,
                           extra_files={"preview.png": preview, MARKER: marker})
    except OSError as exc:  # disk full, read-only; cv2.imwrite reports a failure without errno
        code = exc.errno if exc.errno is not None else errno.EIO
        raise OSError(code, f"cannot write frame folder {out}: {exc.strerror or exc}", str(out)) from None
