"""optigeo study: seeded closed-loop trials through the glass scenes, per depth source."""

from __future__ import annotations

HELP = "closed-loop navigation study: success rates with Wilson CIs per depth source"


def add_arguments(parser) -> None:
    parser.add_argument("--scenes", default="glass_door,glass_partition,glass_obstacles")
    parser.add_argument("--trials", type=int, default=20, help="trials per scene (and per source)")
    parser.add_argument("--sources", default="sensor,oracle",
                        help="depth sources: sensor, oracle, student[:MODEL.onnx], custom:FILE.onnx|module:callable")
    parser.add_argument("--sensor", default="d435", help="sensor preset of the robot camera")
    parser.add_argument("--sensor-set", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a sensor parameter for every trial, e.g. --sensor-set glass_edge_prob=0 "
                             "(repeatable; for stress sweeps and ablations)")
    parser.add_argument("--workers", type=int, default=1, help="trials in parallel processes")
    parser.add_argument("--seed", type=int, default=0, help="base seed of the world seeds")
    parser.add_argument("--time-limit", type=float, default=90.0, help="seconds of simulated time per trial")
    parser.add_argument("--out", default="runs/study", help="output folder")
    parser.add_argument("--resume", action="store_true", help="continue an interrupted study in --out")
    parser.add_argument("--video", action="store_true", help="write an MP4 per trial")
    parser.add_argument("--ray", metavar="ADDRESS", help="run trials as Ray tasks on an existing cluster ('auto', 'ray://host:port'; "
                             "needs the ray extra)")


def split(text: str) -> tuple[str, ...]:
    return tuple(s.strip() for s in text.split(",") if s.strip())


def run(args) -> int:
    from experiments.commands.args import parse_overrides
    from experiments.study.runner import StudyConfig, run_study
    from experiments.study.trial import TrialConfig

    cfg = StudyConfig(scenes=split(args.scenes), trials=args.trials, sources=split(args.sources),
                      seed=args.seed, workers=args.workers, video=args.video,
                      trial=TrialConfig(sensor=args.sensor, time_limit=args.time_limit,
                                        sensor_overrides=tuple(parse_overrides(args.sensor_set, "--sensor-set").items())))
    results = run_study(cfg, args.out, resume=args.resume, ray_address=args.ray)
    for source, s in results["sources"].items():
        lo, hi = s["ci95"]
        print(f"{source:24s} success {s['success']}/{s['trials']} = {100 * s['success_rate']:.1f}% "
              f"(95% CI {100 * lo:.1f}-{100 * hi:.1f}%), SPL {s['spl']:.3f}, outcomes {s['outcomes']}")
    print(f"report: {args.out}/report.md")
    return 0
