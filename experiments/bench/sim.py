"""optigeo bench sim: observations per second vs a bare MuJoCo RGB render."""

from __future__ import annotations

import time

HELP = "observations/s (RGB + truth + masks + sensor depth) beside a bare MuJoCo RGB render"

STUDY_SCENES = ("glass_door", "glass_partition", "glass_obstacles")


def add_arguments(parser) -> None:
    parser.add_argument("--scenes", default=",".join(STUDY_SCENES), help="comma-separated world names")
    parser.add_argument("--sensor", default="d435", help="sensor preset")
    parser.add_argument("--size", default="424x240", help="WIDTHxHEIGHT")
    parser.add_argument("--frames", type=int, default=150, help="frames per measurement block")
    parser.add_argument("--blocks", type=int, default=3, help="alternating blocks (median is reported)")


def _rate(fn, n: int) -> float:
    fn()  # warm-up
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - t0)


def bench_scene(name: str, sensor: str, size: tuple[int, int], frames: int, blocks: int) -> dict:
    """Median obs/s and bare-RGB/s over alternating blocks, one process, same camera."""
    import statistics

    import mujoco
    import numpy as np

    from sim.camera import CameraSpec
    from sim.render import MujocoRenderer
    from sim.sensors import DepthSensor, sensor_config
    from worlds import build_world
    from worlds.optics import GROUP_ROBOT

    world = build_world(name, 0)
    data = mujoco.MjData(world.model)
    mujoco.mj_forward(world.model, data)
    camera = CameraSpec(*size)
    renderer = MujocoRenderer(world.model, camera)
    renderer.place_camera(data, world.views[0])
    depth_sensor = DepthSensor(sensor_config(sensor))
    rng = np.random.default_rng(0)

    bare = mujoco.Renderer(world.model, camera.height, camera.width)
    option = mujoco.MjvOption()
    option.geomgroup[:] = 1  # the groups MujocoRenderer draws: all but the robot's
    option.geomgroup[GROUP_ROBOT] = 0

    def observe():
        frame = renderer.render(data)
        frame.masks()
        depth_sensor.measure(frame, rng)

    def render_only():
        renderer.render(data).masks()

    def bare_rgb():
        bare.update_scene(data, camera="view", scene_option=option)
        bare.render()

    obs, rgb, rend = [], [], []
    for _ in range(blocks):
        obs.append(_rate(observe, frames))
        rgb.append(_rate(bare_rgb, frames))
        rend.append(_rate(render_only, frames))
    bare.close()
    renderer.close()
    o, r, f = statistics.median(obs), statistics.median(rgb), statistics.median(rend)
    return {"scene": name, "obs_per_s": o, "bare_rgb_per_s": r, "render_per_s": f, "ratio": o / r,
            "ngeom": world.model.ngeom}


def run(args) -> int:
    import os

    from sim.camera import parse_size

    size = parse_size(args.size)
    if args.frames < 1 or args.blocks < 1:
        raise ValueError("--frames and --blocks must be >= 1")
    print(f"bench sim: {size[0]}x{size[1]}, sensor {args.sensor}, {args.blocks} blocks x {args.frames} frames, "
          f"1 process, {os.cpu_count()} cores")
    print("obs = RGB + truth + masks + sensor depth; render = obs without the sensor model")
    print(f"{'scene':18s} {'geoms':>5s} {'obs/s':>8s} {'bare RGB/s':>11s} {'ratio':>6s} {'render/s':>9s} "
          f"{'ms: bare':>9s} {'passes+masks':>13s} {'sensor':>7s}")
    for name in [s.strip() for s in args.scenes.split(",") if s.strip()]:
        r = bench_scene(name, args.sensor, size, args.frames, args.blocks)
        ms_obs, ms_bare, ms_render = (1000 / r[k] for k in ("obs_per_s", "bare_rgb_per_s", "render_per_s"))
        print(f"{r['scene']:18s} {r['ngeom']:5d} {r['obs_per_s']:8.1f} {r['bare_rgb_per_s']:11.1f} {r['ratio']:6.2f} "
              f"{r['render_per_s']:9.1f} {ms_bare:9.2f} {ms_render:13.2f} {ms_obs - ms_render:7.2f}")
    return 0
