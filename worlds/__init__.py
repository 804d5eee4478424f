"""What a scene is: specs, procedural generators, MJCF compilation, optical class
of every geom, and the known (opaque-only) static map."""

__all__ = ["STUDY_WORLDS", "WORLDS", "WorldInfo", "build_world", "list_worlds"]


def __getattr__(name: str):
    # Loaded on first use, so `worlds.pose` (all that planners imports) does not load mujoco.
    if name in __all__:
        from worlds import registry

        return getattr(registry, name)
    raise AttributeError(f"module 'worlds' has no attribute {name!r}")
