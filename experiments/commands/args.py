"""Argument parsing the commands share (overrides, seeds, scenes, presets), run before any work."""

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


def parse_overrides(items: list[str], flag: str = "--set") -> dict[str, float | bool]:
    """['a=0.1', 'b=true'] -> {'a': 0.1, 'b': True}; ValueError naming `flag` and a malformed item."""
    out: dict[str, float | bool] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"{flag} {item!r} is not FIELD=VALUE")
        if value.lower() in ("true", "false"):
            out[key] = value.lower() == "true"
            continue
        try:
            out[key] = float(value)
        except ValueError:
            raise ValueError(f"{flag} {item!r}: value is not a number or true/false") from None
    return out


# Sensor-config fields that name the sensor rather than tune it: chosen with --sensor / --preset.
SENSOR_IDENTITY_FIELDS = ("preset", "kind")


def parse_sensor_overrides(items: list[str], flag: str = "--set") -> dict[str, float | bool]:
    """parse_overrides for a sensor preset's fields; ValueError naming `flag` for a field
    that names the sensor (preset, kind) instead of tuning it."""
    out = parse_overrides(items, flag)
    for key in SENSOR_IDENTITY_FIELDS:
        if key in out:
            raise ValueError(f"{flag} {key}=...: {key!r} names the sensor and cannot be overridden; "
                             "choose the preset with --sensor (or --preset)")
    return out


def load_checkpoint(path: str, flag: str, expect: str | None = None):
    """optigeo.checkpoint.load_model(path), with any failure to read the user's file (damaged,
    foreign, a config that is not a mapping) as a ValueError naming `flag` and the file."""
    from optigeo.checkpoint import load_model

    try:
        return load_model(path, expect=expect)
    except (FileNotFoundError, ValueError):
        raise
    except Exception as exc:  # torch / pickle-free loaders raise many types on a foreign file
        raise ValueError(f"{flag} {path}: not a loadable optigeo checkpoint ({type(exc).__name__}: {exc})") from None
