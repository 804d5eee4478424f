"""optigeo bench pbr: seconds per Mitsuba frame on the study scenes, per variant.

A process has one Mitsuba variant, so every variant is timed in its own
subprocess (`python -m experiments.bench.pbr --worker ...`), which prints one JSON
row per measurement.

Hooks for more timings (e.g. the d435-pbr active-stereo sensor):
    * an entry `name: fn` in `WORKER_BENCHES` below, `fn(world, data, camera, variant,
      spp, repeats) -> seconds per frame`; it runs in every variant's subprocess, one
      row per scene and spp, labelled `name`. Add it in this file: the worker is a
      fresh process and sees only what this module defines.
    * `report(rows, extra_rows)` prints the table with any rows measured elsewhere.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import math
import time
from typing import Callable, NamedTuple, Sequence

HELP = "seconds per Mitsuba frame (RGB path tracing, full Frame) on the study scenes, per variant"

STUDY_SCENES = ("glass_door", "glass_partition", "glass_obstacles")
VARIANTS = ("scalar_rgb", "llvm_ad_rgb")


class PbrTiming(NamedTuple):
    """One table row: `seconds` per frame (median over repeats, after a warm-up)."""

    what: str
    scene: str
    variant: str
    spp: int
    width: int
    height: int
    seconds: float


def add_arguments(parser) -> None:
    parser.add_argument("--scenes", default=",".join(STUDY_SCENES), help="comma-separated world names (view 0)")
    parser.add_argument("--size", default="424x240", help="WIDTHxHEIGHT")
    parser.add_argument("--spp", default="16,64", help="comma-separated samples per pixel")
    parser.add_argument("--variants", default=",".join(VARIANTS), help="Mitsuba variants (unavailable ones are skipped)")
    parser.add_argument("--repeats", type=int, default=3, help="timed frames per measurement (median)")
    parser.add_argument("--worker", default=None, help=argparse.SUPPRESS)  # internal: one variant's JSON job


def _median_seconds(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up: scene load, JIT compilation in llvm variants
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def time_rgb(world, data, camera, variant: str, spp: int, repeats: int) -> float:
    """The path-traced RGB pass alone (scene converted and loaded once)."""
    from sim.mitsuba.scene import load_mitsuba, load_scene, scene_dict

    mi = load_mitsuba(variant)
    converted = scene_dict(world.model, data, world.views[0], camera.K, camera.width, camera.height, spp=spp)
    scene = load_scene(converted)
    return _median_seconds(lambda: mi.render(scene, spp=spp), repeats)


def time_frame(world, data, camera, variant: str, spp: int, repeats: int) -> float:
    """`MitsubaRenderer.render`: conversion, RGB, AOV pass and ray-cast truth."""
    from sim.mitsuba.render import MitsubaRenderer

    renderer = MitsubaRenderer(world.model, camera, spp=spp, variant=variant)
    return _median_seconds(lambda: renderer.render(data, world.views[0]), repeats)


# name -> fn(world, data, camera, variant, spp, repeats) -> seconds; run in every variant's worker
def time_d435_pbr(world, data, camera, variant: str, spp: int, repeats: int) -> float:
    """Median seconds of `ActiveStereoSensor.measure_scene` (convert, render the IR pair
    at the matching resolution, match) at world.views[0], after a warm-up; `spp` IR
    samples per pixel. NaN in scalar variants, where the sensor does not run."""
    import numpy as np

    from sim.sensors.active_stereo import ActiveStereoSensor
    from sim.sensors.active_stereo_config import pbr_config

    if variant.startswith("scalar"):
        return math.nan
    sensor = ActiveStereoSensor(pbr_config("d435-pbr", spp=spp), variant=variant)

    return _median_seconds(lambda: sensor.measure_scene(world.model, data, world.views[0], camera,
                                                        np.random.default_rng(0)), repeats)


WORKER_BENCHES: dict[str, Callable[..., float]] = {"rgb": time_rgb, "frame": time_frame, "d435-pbr": time_d435_pbr}


def _worker(job: dict) -> list[PbrTiming]:
    import mujoco

    from sim.camera import CameraSpec
    from worlds import build_world

    camera = CameraSpec(*job["size"])
    rows = []
    for name in job["scenes"]:
        world = build_world(name, 0)
        data = mujoco.MjData(world.model)
        mujoco.mj_forward(world.model, data)
        for spp in job["spp"]:
            for what, fn in WORKER_BENCHES.items():
                seconds = fn(world, data, camera, job["variant"], spp, job["repeats"])
                rows.append(PbrTiming(what, name, job["variant"], spp, camera.width, camera.height, seconds))
    return rows


def bench_variant(variant: str, scenes: Sequence[str], size: tuple[int, int], spps: Sequence[int],
                  repeats: int) -> list[PbrTiming]:
    """Time one variant in a fresh subprocess; returns its rows."""
    job = {"variant": variant, "scenes": list(scenes), "size": list(size), "spp": list(spps), "repeats": repeats}
    cmd = [sys.executable, "-m", "experiments.bench.pbr", "--worker", json.dumps(job)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"bench pbr worker for {variant} failed (exit {proc.returncode}): {tail}")
    return [PbrTiming(*json.loads(line)) for line in proc.stdout.splitlines() if line.startswith("[")]


def report(rows: Sequence[PbrTiming], extra_rows: Sequence[PbrTiming] = ()) -> str:
    """The table: one line per (what, scene, variant, spp), seconds per frame."""
    lines = [f"{'what':10s} {'scene':16s} {'variant':12s} {'size':>8s} {'spp':>5s} {'s/frame':>8s} {'frames/s':>9s}"]
    for r in [*rows, *extra_rows]:
        lines.append(f"{r.what:10s} {r.scene:16s} {r.variant:12s} {f'{r.width}x{r.height}':>8s} {r.spp:5d} "
                     f"{r.seconds:8.3f} {1.0 / r.seconds:9.2f}")
    return "\n".join(lines)


def _ints(text: str, flag: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"{flag} {text!r} is not a comma-separated list of integers") from None
    if not values:
        raise ValueError(f"{flag} is empty")
    return values


def run(args, extra_rows: Sequence[PbrTiming] = ()) -> int:
    from sim.camera import CameraSpec, parse_size
    from sim.mitsuba.render import check_spp
    from sim.mitsuba.scene import choose_variant, import_mitsuba

    size = parse_size(args.size)
    CameraSpec(*size)
    spps = [check_spp(s) for s in _ints(args.spp, "--spp")]
    if args.repeats < 1:
        raise ValueError(f"--repeats must be >= 1, got {args.repeats}")
    from experiments.commands.args import scene_list
    from worlds import WORLDS

    scenes = scene_list(args.scenes, WORLDS, "unknown world {s}")
    mi = import_mitsuba()
    wanted = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = [v for v in wanted if v not in mi.variants()]
    if unknown:
        raise ValueError(f"--variants {unknown} unknown; expected some of {mi.variants()}")
    usable = [v for v in wanted if v != "llvm_ad_rgb" or choose_variant() == "llvm_ad_rgb"]
    print(f"bench pbr: Mitsuba {mi.__version__}, {size[0]}x{size[1]}, spp {spps}, median of {args.repeats} "
          f"after a warm-up, view 0, {os.cpu_count()} cores; each variant in its own process")
    print("what: rgb = path-traced RGB pass of a loaded scene; frame = MitsubaRenderer.render "
          "(convert + RGB + AOV + ray-cast truth)")
    for v in wanted:
        if v not in usable:
            print(f"skipped {v}: it does not run here (needs libLLVM 19 / DRJIT_LIBLLVM_PATH)")
    rows = [row for v in usable for row in bench_variant(v, scenes, size, spps, args.repeats)]
    print(report(rows, extra_rows))
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    ns = parser.parse_args()
    if ns.worker is None:
        sys.exit(run(ns))
    for row in _worker(json.loads(ns.worker)):
        print(json.dumps(list(row)), flush=True)
