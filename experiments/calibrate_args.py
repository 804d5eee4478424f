"""Argument checks the calibrate-* and bench commands share, run before any rendering."""

from __future__ import annotations

import argparse
from typing import Iterable


def seed_list(args: argparse.Namespace) -> list[int]:
    """--seed, --seeds -> [seed, ..., seed + seeds - 1]; ValueError naming the bad flag."""
    if args.seeds < 1:
        raise ValueError(f"--seeds={args.seeds}: expected at least 1")
    if args.seed < 0:
        raise ValueError(f"--seed={args.seed}: expected >= 0")
    return list(range(args.seed, args.seed + args.seeds))


def pbr_preset_name(name: str, flag: str) -> str:
    """`name` if it is a physically based preset; ValueError listing them otherwise."""
    from sim.sensors.active_stereo_config import PBR_PRESETS

    if name not in PBR_PRESETS:
        raise ValueError(f"{flag} {name!r}: expected a physically based preset, one of {sorted(PBR_PRESETS)}")
    return name


def scene_list(text: str, allowed: Iterable[str], unknown: str) -> list[str]:
    """'a,b' -> ['a', 'b'], each in `allowed`; ValueError '--scenes: <unknown> ...' otherwise."""
    allowed = list(allowed)
    scenes = [s.strip() for s in text.split(",") if s.strip()]
    if not scenes:
        raise ValueError("--scenes is empty")
    for s in scenes:
        if s not in allowed:
            raise ValueError(f"--scenes: {unknown.format(s=repr(s))}; expected some of {sorted(allowed)}")
    return scenes
