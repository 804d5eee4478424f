"""optigeo gen-data: a frame-format training dataset rendered from the worlds."""

from __future__ import annotations

HELP = "render a resumable training dataset (RGB, depth, masks, sensor depth) from the worlds"


def add_arguments(parser) -> None:
    from experiments.datagen.gen_data import DEFAULT_WORLDS, GenConfig

    d = GenConfig()
    parser.add_argument("--out", required=True, help="dataset folder (rerun to resume)")
    parser.add_argument("--frames", type=int, default=d.frames)
    parser.add_argument("--worlds", default=",".join(DEFAULT_WORLDS))
    parser.add_argument("--views-per-world", type=int, default=d.views_per_world)
    parser.add_argument("--seed", type=int, default=d.seed, help="base world seed (keep away from study seeds)")
    parser.add_argument("--size", default=f"{d.width}x{d.height}")
    parser.add_argument("--sensor", default=d.sensor)


def run(args) -> int:
    from experiments.datagen.gen_data import GenConfig, generate
    from sim.camera import parse_size

    w, h = parse_size(args.size)
    cfg = GenConfig(worlds=tuple(s.strip() for s in args.worlds.split(",") if s.strip()), frames=args.frames,
                    views_per_world=args.views_per_world, seed=args.seed, width=w, height=h, sensor=args.sensor)
    info = generate(cfg, args.out)
    print(f"dataset {args.out}: {info['frames']} frames {info['counts']}")
    return 0
