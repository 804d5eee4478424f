"""`optigeo worlds`: list the registered worlds, or build one and summarise it."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "list the registered worlds (name + description), or build one with --build"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--build", metavar="NAME", help="build this world and print a summary")
    parser.add_argument("--seed", type=int, default=0, help="seed for --build (non-negative int)")
    parser.add_argument("--xml", type=Path, help="with --build: write the world's MJCF here")


def run(args: argparse.Namespace) -> int:
    from worlds import build_world, list_worlds
    from worlds.optics import OPTICAL_CLASSES, geom_classes

    if args.build is None:
        if args.xml is not None:
            raise ValueError("--xml needs --build NAME")
        for name, description in list_worlds():
            print(f"{name:20s} {description}")
        return 0
    world = build_world(args.build, args.seed)
    counts = {c: int((geom_classes(world.model) == i).sum()) for i, c in enumerate(OPTICAL_CLASSES)}
    occ = world.static_map.occupied
    print(f"{world.name} seed={world.seed} geoms={world.model.ngeom} {counts} views={len(world.views)} "
          f"static_map={occ.shape[1]}x{occ.shape[0]} cells ({occ.mean():.1%} occupied)")
    if world.start is not None:
        print(f"start={tuple(round(v, 3) for v in world.start)} goal={world.goal}")
    if args.xml is not None:
        args.xml.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.xml.with_suffix(args.xml.suffix + ".tmp")
        tmp.write_text(world.xml)
        tmp.replace(args.xml)
        print(f"wrote {args.xml}")
    return 0
