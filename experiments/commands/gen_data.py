"""optigeo gen-data: a frame-format training dataset rendered from the worlds."""

from __future__ import annotations

HELP = ("render a resumable dataset (RGB, label, clean truth, sensor depth, masks) from the worlds; "
        "--label sensor makes the label the simulated sensor's depth")


def add_arguments(parser) -> None:
    from experiments.datagen.gen_data import DEFAULT_WORLDS, LABEL_TYPES, POSES, SEED_RANGES, GenConfig

    d = GenConfig()
    ranges = ", ".join(f"{k} {r.start}..{r.stop - 1}" for k, r in SEED_RANGES.items())
    parser.add_argument("--out", required=True, help="dataset folder (rerun to resume)")
    parser.add_argument("--frames", type=int, default=d.frames)
    parser.add_argument("--worlds", default=",".join(DEFAULT_WORLDS))
    parser.add_argument("--views-per-world", type=int, default=d.views_per_world)
    parser.add_argument("--seed", type=int, default=d.seed,
                        help=f"base world seed, inside one range ({ranges}); default {d.seed}")
    parser.add_argument("--size", default=f"{d.width}x{d.height}")
    parser.add_argument("--sensor", default=d.sensor, help="frame-based sensor preset simulated for every frame")
    parser.add_argument("--label", default=d.label, choices=sorted(LABEL_TYPES),
                        help="what depth.npy holds: the rendered truth (label_type synthetic) or the "
                             "sensor's depth (label_type sensor); the truth is always kept as depth_truth.npy")
    parser.add_argument("--pose", default=d.pose, choices=POSES,
                        help="robot-view cameras: varied heights and pitch; exactly the study robot's "
                             "camera mount (for a metric model fine-tuned to it); that mount "
                             "0.25-2.5 m from glass, facing it (approach); or where --driver's own study "
                             "trial in each world took the robot (visited: DAgger data)")
    parser.add_argument("--driver", default="", metavar="M.onnx",
                        help="with --pose visited: the ONNX student whose trials (the `student:M.onnx` "
                             "source, the study's defaults) give the poses")


def run(args) -> int:
    from collections import Counter
    from pathlib import Path

    from experiments.datagen.gen_data import GenConfig, generate
    from optigeo.atomic import file_sha256
    from sim.camera import parse_size

    w, h = parse_size(args.size)
    if args.driver and not Path(args.driver).is_file():
        raise FileNotFoundError(f"--driver {args.driver}: no such file")
    cfg = GenConfig(worlds=tuple(s.strip() for s in args.worlds.split(",") if s.strip()), frames=args.frames,
                    views_per_world=args.views_per_world, seed=args.seed, width=w, height=h, sensor=args.sensor,
                    label=args.label, pose=args.pose, driver=args.driver,
                    driver_sha256=file_sha256(args.driver) if args.driver else "")
    outcomes, visited = Counter(), None
    if cfg.pose == "visited":
        from experiments.study.visits import visited_poses  # runs the study's trials: navigation, onnxruntime

        visited = visited_poses(args.driver, outcomes)
    info = generate(cfg, args.out, visited=visited)
    print(f"dataset {args.out}: {info['frames']} frames {info['counts']}, label_type {info['label_type']}, "
          f"world seeds {info['world_seeds'][0]}..{info['world_seeds'][1]} ({info['split']})")
    if visited is not None:
        print(f"driver trials run now (worlds of frames not generated before): {dict(outcomes)}")
    return 0
