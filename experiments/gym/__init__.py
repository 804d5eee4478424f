"""The gymnasium environment of the testbed; importing this package registers its ids.

    import gymnasium as gym
    import experiments.gym
    env = gym.make("optigeo/GlassNav-GlassObstacles-v0", source="oracle", render_mode="rgb_array")

`optigeo/GlassNav-v0` draws one of the three study scenes per reset; the other ids fix
one scene. Every `GlassNavConfig` field is a `gym.make` keyword (see `GlassNavEnv`).
It lives in `experiments` because it composes the simulator with the navigation stack.
"""

from __future__ import annotations

import gymnasium as gym

from experiments.gym.config import ENV_SCENES, GlassNavConfig
from experiments.gym.env import GlassNavEnv

ENTRY_POINT = "experiments.gym.env:GlassNavEnv"

# id -> scene fixed by it (None: a study scene drawn per reset)
ENV_IDS: dict[str, str | None] = {
    "optigeo/GlassNav-v0": None,
    "optigeo/GlassNav-GlassDoor-v0": "glass_door",
    "optigeo/GlassNav-GlassPartition-v0": "glass_partition",
    "optigeo/GlassNav-GlassObstacles-v0": "glass_obstacles",
}

for _id, _scene in ENV_IDS.items():
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=ENTRY_POINT, kwargs={"scene": _scene}, disable_env_checker=False)


def env_id(scene: str | None) -> str:
    """The registered id of a scene (None: the id that draws a study scene per reset)."""
    for key, value in ENV_IDS.items():
        if value == scene:
            return key
    raise ValueError(f"no registered environment for scene {scene!r}; expected one of "
                     f"{[s for s in ENV_IDS.values() if s]} or None")


def make_env(id: str = "optigeo/GlassNav-v0", **kwargs) -> gym.Env:
    """`gym.make(id, **kwargs)` from an importable function, picklable for vector envs:
    `gym.vector.AsyncVectorEnv([functools.partial(make_env, id)] * 4, context="spawn")`
    (spawn, because a forked child of a process that has rendered hangs in EGL)."""
    return gym.make(id, **kwargs)


__all__ = ["ENV_IDS", "ENV_SCENES", "GlassNavConfig", "GlassNavEnv", "env_id", "make_env"]
