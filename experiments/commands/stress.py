"""optigeo stress: sweep sensor or navigation parameters, one study per grid cell."""

from __future__ import annotations

HELP = "stress sweep: success per depth source over a grid of sensor / navigation parameters"


def add_arguments(parser) -> None:
    parser.add_argument("--param", action="append", default=[], metavar="NAME=a:b:n|x,y,z",
                        help="a swept parameter: n evenly spaced values from a to b inclusive, or a list; "
                             "NAME is a field of the sensor preset or a navigation key (repeatable: the grid "
                             "is the product)")
    parser.add_argument("--sources", default="sensor,oracle",
                        help="depth sources: sensor, oracle, student (the shipped model), student:M.onnx, "
                             "custom:..., or LABEL=SPEC")
    parser.add_argument("--trials", type=int, default=5, help="trials per scene in every cell")
    parser.add_argument("--scenes", default=None, help="comma-separated scenes (default: the study scenes)")
    parser.add_argument("--sensor", default="d435", help="sensor preset the sensor parameters modify")
    parser.add_argument("--nav-profile", default=None, help="navigation profile the navigation parameters modify "
                                                            "(default: the default profile)")
    parser.add_argument("--seed", type=int, default=0, help="base seed of the world seeds")
    parser.add_argument("--time-limit", type=float, default=90.0, help="seconds of simulated time per trial")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--workers", type=int, default=1, help="trials in parallel processes")
    group.add_argument("--ray", metavar="ADDRESS", help="run trials as Ray tasks on an existing cluster")
    parser.add_argument("--out", required=True, help="output folder (sweep.csv, sweep.png, cells/)")
    parser.add_argument("--resume", action="store_true", help="continue an interrupted sweep in --out")
    parser.add_argument("--force", action="store_true", help="start over in --out (removes only the sweep's files)")


def run(args) -> int:
    from experiments.commands.args import scene_list
    from experiments.stress.grid import parse_params
    from experiments.stress.sources import parse_sources
    from experiments.stress.sweep import SweepConfig, run_sweep
    from planners.config import DEFAULT_NAV_PROFILE
    from worlds import STUDY_WORLDS, WORLDS

    profile = args.nav_profile or DEFAULT_NAV_PROFILE
    scenes = STUDY_WORLDS if args.scenes is None else tuple(scene_list(args.scenes, WORLDS, "unknown scene {s}"))
    cfg = SweepConfig(params=parse_params(args.param, args.sensor, profile), sources=parse_sources(args.sources),
                      scenes=scenes, trials=args.trials, seed=args.seed, sensor=args.sensor, nav_profile=profile,
                      time_limit=args.time_limit, workers=args.workers)
    rows = run_sweep(cfg, args.out, resume=args.resume, force=args.force, ray_address=args.ray)
    print(f"{len(rows)} rows ({len(cfg.cells())} cells x {len(cfg.sources)} sources): {args.out}/sweep.csv, "
          f"plot {args.out}/sweep.png")
    return 0
