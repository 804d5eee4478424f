"""What a scene is: specs, procedural generators, MJCF compilation, optical class
of every geom, and the known (opaque-only) static map."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from worlds.registry import STUDY_WORLDS, WORLDS, WorldInfo, build_world, list_worlds  # noqa: E402

__all__ = ["STUDY_WORLDS", "WORLDS", "WorldInfo", "build_world", "list_worlds"]
