"""optigeo study: seeded closed-loop trials through the glass scenes, per depth source.

Exit codes: 0 done; 1 done but some trials errored (a broken source, the wall-clock
limit, a crash; `--allow-errors` makes that 0, `--resume` retries them); 2 bad input,
nothing run.
"""

from __future__ import annotations

HELP = "closed-loop navigation study: success rates with Wilson CIs per depth source"


def add_arguments(parser) -> None:
    from experiments.study.workers import DEFAULT_TRIAL_TIMEOUT  # stdlib only: --help stays fast

    parser.add_argument("--scenes", default="glass_door,glass_partition,glass_obstacles")
    parser.add_argument("--trials", type=int, default=20, help="trials per scene (and per source)")
    parser.add_argument("--sources", default="sensor,oracle",
                        help="depth sources: sensor, oracle, oracle:scale=S (the truth times S), student (the "
                             "shipped models/optigeo-student.onnx), student:MODEL.onnx, student-aligned:MODEL.onnx, "
                             "custom:FILE.onnx, custom:module:callable")
    parser.add_argument("--sensor", default="d435", help="sensor preset of the robot camera")
    parser.add_argument("--sensor-set", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a sensor parameter for every trial, e.g. --sensor-set glass_edge_prob=0 "
                             "(repeatable; for stress sweeps and ablations)")
    parser.add_argument("--nav-profile", default=None, metavar="NAME",
                        help="navigation profile (planners.config.NAV_PROFILES; default DEFAULT_NAV_PROFILE)")
    parser.add_argument("--nav-set", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a navigation parameter, e.g. --nav-set costmap.min_obstacle_height=0.1 "
                             "(repeatable)")
    parser.add_argument("--controller", default="", metavar="SPEC",
                        help="'' = the profile's own local controller; rpp or mppi; ppo:PATH = an RL policy "
                             "drives instead of the navigator (needs the rl extra)")
    parser.add_argument("--workers", type=int, default=1, help="trials in parallel processes")
    parser.add_argument("--seed", type=int, default=0, help="base seed of the world seeds")
    parser.add_argument("--time-limit", type=float, default=90.0, help="seconds of simulated time per trial")
    parser.add_argument("--trial-timeout", type=float, default=DEFAULT_TRIAL_TIMEOUT, metavar="SECONDS",
                        help=f"wall-clock seconds per trial before it is stopped and filed as an error "
                             f"(default {DEFAULT_TRIAL_TIMEOUT:g})")
    parser.add_argument("--out", default="runs/study", help="output folder (new, empty, or an earlier study's)")
    parser.add_argument("--resume", action="store_true", help="continue an interrupted study in --out "
                                                              "(errored trials run again)")
    parser.add_argument("--force", action="store_true", help="start over in an earlier study's --out "
                                                             "(removes only the study's own files)")
    parser.add_argument("--allow-errors", action="store_true", help="exit 0 even when some trials errored")
    parser.add_argument("--video", action="store_true", help="write an MP4 per trial")
    parser.add_argument("--ray", metavar="ADDRESS", help="run trials as Ray tasks on an existing cluster ('auto', 'ray://host:port'; "
                             "needs the ray extra)")


def split(text: str) -> tuple[str, ...]:
    return tuple(s.strip() for s in text.split(",") if s.strip())


def _flagged(flag: str, make):
    """make(), with a ValueError's message prefixed by the flag at fault."""
    try:
        return make()
    except ValueError as exc:
        raise ValueError(f"{flag}: {exc}") from None


def trial_config(args):
    """The TrialConfig of the arguments; ValueError naming the flag at fault."""
    from experiments.commands.args import parse_overrides, parse_sensor_overrides
    from experiments.study.trial import TrialConfig, check_controller
    from planners.config import DEFAULT_NAV_PROFILE, nav_config

    sensor_set = tuple(parse_sensor_overrides(args.sensor_set, "--sensor-set").items())
    nav_set = tuple(parse_overrides(args.nav_set, "--nav-set").items())
    profile = args.nav_profile or DEFAULT_NAV_PROFILE
    _flagged("--controller", lambda: check_controller(args.controller))
    _flagged("--nav-set" if nav_set else "--nav-profile", lambda: nav_config(profile, dict(nav_set)))
    trial = _flagged("--controller" if args.controller else "--time-limit", lambda: TrialConfig(
        sensor=args.sensor, time_limit=args.time_limit, sensor_overrides=sensor_set, nav_profile=profile,
        nav_overrides=nav_set, controller=args.controller))
    _flagged("--sensor-set" if sensor_set else "--sensor", trial.sensor_config)
    return trial


def _policy_loader(cfg):
    """experiments.rl.driver.load_driver for a `ppo:` controller (the command layer may import
    the RL package; the study itself does not), else None."""
    if cfg.trial.policy_path is None:
        return None
    try:
        from experiments.rl.driver import load_driver
    except ImportError as exc:
        raise ValueError(f"--controller ppo: needs the rl extra (pip install -e '.[rl]'): {exc}") from None
    return load_driver


def run(args) -> int:
    import sys

    from experiments.study.runner import StudyConfig, run_study

    cfg = StudyConfig(scenes=split(args.scenes), trials=args.trials, sources=split(args.sources),
                      seed=args.seed, workers=args.workers, video=args.video, trial=trial_config(args),
                      trial_timeout=args.trial_timeout)
    results = run_study(cfg, args.out, resume=args.resume, ray_address=args.ray, force=args.force,
                        warn=lambda message: print(message, file=sys.stderr), policy_loader=_policy_loader(cfg))
    for source, s in results["sources"].items():
        if s["trials"]:
            lo, hi = s["ci95"]
            print(f"{source:24s} success {s['success']}/{s['trials']} = {100 * s['success_rate']:.1f}% "
                  f"(95% CI {100 * lo:.1f}-{100 * hi:.1f}%), SPL {s['spl']:.3f}, outcomes {s['outcomes']}")
        else:
            print(f"{source:24s} no trial ran to an outcome, outcomes {s['outcomes']}")
    print(f"report: {args.out}/report.md")
    errors = results["errors"]
    if errors:
        print(f"study: {errors} of {len(results['trials'])} trials errored and are left out of the rates "
              f"(see {args.out}/report.md); `--resume` retries them", file=sys.stderr)
        return 0 if args.allow_errors else 1
    return 0
