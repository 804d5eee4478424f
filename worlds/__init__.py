"""What a scene is: specs, procedural generators, MJCF compilation, optical class
of every geom, and the known (opaque-only) static map."""

from worlds.registry import STUDY_WORLDS, WORLDS, WorldInfo, build_world, list_worlds

__all__ = ["STUDY_WORLDS", "WORLDS", "WorldInfo", "build_world", "list_worlds"]
