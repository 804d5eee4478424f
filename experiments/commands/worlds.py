"""`optigeo worlds`: list the registered worlds, or build one and summarise it."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "list the registered worlds (name + description), or build one with --build"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--build", metavar="NAME", help="build this world and print a summary")
    parser.add_argument("--seed", type=int, default=0, help="seed for --build (non-negative int)")
    parser.add_argument("--xml", type=Path, help="with --build: write the world's MJCF here")
    parser.add_argument("--force", action="store_true", help="overwrite an --xml file this command wrote earlier")


XML_STAMP = "<!-- written by optigeo worlds"


def _xml_is_ours(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(len(XML_STAMP)).decode(errors="replace") == XML_STAMP
    except OSError:
        return False


def run(args: argparse.Namespace) -> int:
    from experiments.io import claim_output_file, write_output_file
    from worlds import build_world, list_worlds
    from worlds.optics import OPTICAL_CLASSES, geom_classes

    xml = None
    if args.xml is not None and args.build is not None:
        xml = claim_output_file(args.xml, "worlds", flag="--xml", force=args.force, owned=_xml_is_ours)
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
    if xml is not None:
        write_output_file(xml, f"{XML_STAMP} --build {world.name} --seed {world.seed} -->\n{world.xml}".encode())
        print(f"wrote {args.xml}")
    return 0
