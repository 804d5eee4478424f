"""`optigeo calibrate-real`: simulated vs real D435 statistics on tabletop glassware
(every view of tabletop_glassware seeds seed..seed+scenes-1, 424x240, truth 0.3-1.3 m);
with `--study`, the navigation acceptance table of the preset on the rendered study
scenes instead."""

from __future__ import annotations

import argparse

import numpy as np

HELP = "compare a simulated depth sensor on tabletop glassware with 4 real D435 frames (--study: study scenes)"
SOURCES = ("worlds", "synthetic")
COMMAND = "calibrate-real"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default="d435", help="sensor preset (default d435)")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a field of the preset (repeatable), e.g. --set glass_edge_prob=0")
    parser.add_argument("--scenes", type=int, default=10, help="tabletop_glassware worlds to render (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="first world seed; sensor noise is seeded from it")
    parser.add_argument("--source", choices=SOURCES, default="worlds",
                        help="worlds: render tabletop_glassware with MuJoCo (default); synthetic: the "
                             "analytic glass-cylinder proxy of sim.sensors.synthetic")
    parser.add_argument("--real-dir", default=None, help="ClearGrasp real D435 folder (default: data/cleargrasp-real-d435 in this repository)")
    parser.add_argument("--json", default=None, help="also write the table rows to this JSON file")
    parser.add_argument("--force", action="store_true", help="overwrite an earlier --json of this command")
    parser.add_argument("--study", action="store_true",
                        help="instead: the navigation acceptance table on glass_door, glass_partition and "
                             "glass_obstacles (views[0] and a closer view), seeds seed..seed+study-seeds-1")
    parser.add_argument("--study-seeds", type=int, default=10, help="seeds per study scene (default 10)")


def world_frames(n_scenes: int, seed: int, size: tuple[int, int] = (424, 240)) -> list:
    """Render every view of `n_scenes` tabletop_glassware worlds (seeds seed..seed+n-1)."""
    import mujoco

    from sim.camera import CameraSpec
    from sim.render import MujocoRenderer

    try:
        from worlds import build_world
    except ImportError:
        raise ValueError("worlds.build_world is not available yet; run with --source synthetic") from None

    frames = []
    for s in range(seed, seed + n_scenes):
        world = build_world("tabletop_glassware", s)
        data = mujoco.MjData(world.model)
        mujoco.mj_forward(world.model, data)
        renderer = MujocoRenderer(world.model, CameraSpec(*size))
        try:
            frames.extend(renderer.render(data, T) for T in world.views)
        finally:
            renderer.close()
    return frames


def synthetic_frames(n_scenes: int, seed: int) -> list:
    from sim.sensors.synthetic import tabletop_glass_frame

    return [tabletop_glass_frame(np.random.default_rng([seed, i])) for i in range(n_scenes)]


def run(args: argparse.Namespace) -> int:
    from experiments.calibration.real import REAL_DIR, compare, format_table, real_stats, sim_stats
    from experiments.commands.args import parse_sensor_overrides
    from experiments.io import claim_output_file
    from sim.sensors import DepthSensor, sensor_config

    args.json = claim_output_file(args.json, COMMAND, flag="--json", force=args.force) if args.json else None
    if args.scenes < 1:
        raise ValueError(f"--scenes={args.scenes}: expected at least 1")
    if args.seed < 0:
        raise ValueError(f"--seed={args.seed}: expected >= 0")
    if args.study:
        if args.set:
            raise ValueError("--set applies to the tabletop comparison, not to --study")
        return run_study(args)
    sensor = DepthSensor(sensor_config(args.preset, **parse_sensor_overrides(args.set)))
    real = real_stats(args.real_dir or REAL_DIR)
    frames = (world_frames if args.source == "worlds" else synthetic_frames)(args.scenes, args.seed)
    depths = [sensor.measure(f, np.random.default_rng([args.seed, i, 0x5E45])) for i, f in enumerate(frames)]
    rows = compare(real, sim_stats(frames, depths))
    print(f"preset {args.preset}, {len(frames)} frames ({args.source}) from {args.scenes} scenes "
          f"(seed {args.seed}); real: {len(real)} ClearGrasp D435 frames; truth 0.3-1.3 m")
    print(format_table(rows))
    if args.json:
        from experiments.io import write_output_json

        write_output_json(args.json, COMMAND, {"preset": sensor.cfg.to_dict(), "source": args.source,
                                               "scenes": args.scenes, "seed": args.seed, "rows": rows})
    # exit 1 when a sensor statistic misses the real range, so scripts can gate on it
    return 0 if all(r["in_range"] for r in rows if r["sensor_stat"]) else 1


def run_study(args: argparse.Namespace) -> int:
    """Print the study acceptance table; exit 1 when a row fails."""
    from experiments.calibration.real import format_study, study_rows
    from worlds import STUDY_WORLDS

    if args.study_seeds < 1:
        raise ValueError(f"--study-seeds={args.study_seeds}: expected at least 1")
    seeds = range(args.seed, args.seed + args.study_seeds)
    rows = study_rows(STUDY_WORLDS, seeds, args.preset)
    print(f"preset {args.preset} on the rendered study scenes, seeds {seeds.start}-{seeds.stop - 1}, 424x240; "
          "views: start = views[0] (robot camera), closer = the same camera moved until the glass is 1.2 m ahead")
    print(format_study(rows))
    if args.json:
        from experiments.io import write_output_json

        write_output_json(args.json, COMMAND, {"preset": args.preset, "seeds": list(seeds), "rows": rows})
    return 0 if all(r["passes"] for r in rows) else 1
