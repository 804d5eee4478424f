"""optigeo gen-targeted: the paper's transparency-targeted rendering set."""

from __future__ import annotations

HELP = ("render the transparency-targeted set (object-centric tabletop glassware orbits, "
        "general indoor scenes): resumable, clean depth")


def add_arguments(parser) -> None:
    from experiments.datagen.gen_targeted import CHOICES, RENDERERS, TargetedConfig

    d = TargetedConfig()
    parser.add_argument("--subset", default=d.subset, help=f"one of {', '.join(sorted(CHOICES))}")
    parser.add_argument("--scenes", type=int, default=d.scenes, help="scenes per subset")
    parser.add_argument("--views", type=int, default=d.views, help="views per scene (the paper: 8)")
    parser.add_argument("--out", required=True, help="dataset folder (rerun to resume)")
    parser.add_argument("--size", default=f"{d.width}x{d.height}", help="WIDTHxHEIGHT, 4:3 (max 960x720)")
    parser.add_argument("--spp", type=int, default=d.spp, help="path-tracer samples per pixel")
    parser.add_argument("--seed", type=int, default=d.seed, help="base world seed")
    parser.add_argument("--renderer", default=d.renderer, help=f"one of {', '.join(sorted(RENDERERS))}")


def run(args) -> int:
    from experiments.datagen.gen_targeted import TargetedConfig, generate_targeted
    from sim.camera import parse_size

    w, h = parse_size(args.size)
    cfg = TargetedConfig(subset=args.subset, scenes=args.scenes, views=args.views, width=w, height=h,
                         spp=args.spp, seed=args.seed, renderer=args.renderer)
    info = generate_targeted(cfg, args.out)
    for name, s in info["subsets"].items():
        print(f"{name}: {s['scenes']} scenes, {s['images']} images ({s['views_rejected']} views rejected)")
    print(f"dataset {args.out}: {info['total']['images']} images")
    return 0
