"""Registry of world generators: name -> (generator, one-line description)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from worlds.indoor import indoor_scene
from worlds.study_scenes import (glass_door_scene, glass_obstacles_bare_scene, glass_obstacles_scene,
                                 glass_partition_scene)
from worlds.tabletop import tabletop_scene
from worlds.world import World


@dataclass(frozen=True)
class WorldInfo:
    """A registered generator: `generator(seed) -> World` and a one-line description."""

    generator: Callable[[int], World]
    description: str


WORLDS: dict[str, WorldInfo] = {
    "glass_door": WorldInfo(glass_door_scene, "study: room split by a wall, closed glass door on the direct "
                                              "route, open doorway 2.1-2.5 m to one side"),
    "glass_partition": WorldInfo(glass_partition_scene, "study: hall with a frameless glass wall across it "
                                                        "and a 1.0-1.3 m gap at one end"),
    "glass_obstacles": WorldInfo(glass_obstacles_scene, "study: glass display cases and glass tables with "
                                                        "glassware across the route, corridors around"),
    "glass_obstacles_bare": WorldInfo(glass_obstacles_bare_scene, "study variant: glass_obstacles with the same "
                                                                  "seed, the tables and cases bare (no glassware)"),
    "indoor_random": WorldInfo(indoor_scene, "random 2-3 room floor: glass doors (closed/ajar), partition, "
                                             "mirrors, metal, clutter; views aimed at glass/mirrors"),
    "tabletop_glassware": WorldInfo(tabletop_scene, "ClearGrasp-like table with 3-6 cups, 3-6 wine glasses, "
                                                    "bottles; views from 0.3-1.3 m"),
}

STUDY_WORLDS: tuple[str, ...] = ("glass_door", "glass_partition", "glass_obstacles")


def build_world(name: str, seed: int) -> World:
    """Generate world `name` from `seed` (a non-negative int); same seed -> same world.

    Raises:
        ValueError: unknown name (lists the valid ones) or a bad seed.
    """
    try:
        info = WORLDS[name]
    except KeyError:
        raise ValueError(f"unknown world {name!r}; expected one of {sorted(WORLDS)}") from None
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"world seed must be a non-negative int, got {seed!r}")
    return info.generator(seed)


def list_worlds() -> list[tuple[str, str]]:
    """(name, description) of every registered world, in registry order."""
    return [(name, info.description) for name, info in WORLDS.items()]
