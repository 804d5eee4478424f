"""A trained policy as a study controller: `--controller ppo:DIR/model.zip`.

The trial loop calls the driver once per control tick in place of `episode.navigate`:

    depth, K, T = episode.perceive()
    cmd = driver(episode, depth, K, T)
    collision = episode.advance(cmd)

The driver marks the navigator's costmap with the frame itself (`episode.update_costmap`,
or `episode.navigate` for a residual policy), builds the observation the environment
gives (`experiments.gym.observation.observe` with the config the policy was trained on)
and holds each action for the trained `action_repeat` ticks, so the policy acts in a
trial exactly as in `GlassNavEnv` on the same world.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from planners.types import Command
from experiments.gym.observation import observe, to_command
from experiments.rl.train import load_env_config
from experiments.study.trial import POLICY_LOADERS

Driver = Callable[[object, "np.ndarray | None", "np.ndarray | None", "np.ndarray | None"], Command]


class PolicyDriver:
    """Calls `act(observation) -> action` of a policy trained on the GlassNavConfig `cfg`."""

    def __init__(self, act: Callable[[dict], np.ndarray], cfg) -> None:
        self.act, self.cfg = act, cfg
        self._episode = None
        self._depth = None
        self._action = None

    def __call__(self, episode, depth, K, T) -> Command:

        if episode is not self._episode or episode.steps == 0:  # a new trial
            self._episode, self._depth, self._action = episode, None, None
        if depth is not None:
            self._depth = depth
        nav_cmd = None
        if self.cfg.controller == "residual":
            nav_cmd = episode.navigate(depth, K, T)
        elif depth is not None:
            episode.update_costmap(depth, K, T)
        if self._action is None or episode.steps % self.cfg.action_repeat == 0:
            self._action = np.asarray(self.act(observe(episode, self._depth, self.cfg, nav_cmd)))
        return to_command(self._action, self.cfg, nav_cmd)


def load_driver(path: str | Path) -> PolicyDriver:
    """The driver of a PPO policy saved by `optigeo rl train` (DIR/model.zip, with DIR/env.json).

    Raises FileNotFoundError for a missing model or env.json.
    """
    import torch
    from stable_baselines3 import PPO


    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such policy file (DIR/model.zip from `optigeo rl train`)")
    cfg = load_env_config(path)
    torch.set_num_threads(1)
    model = PPO.load(str(path), device="cpu")
    return PolicyDriver(lambda obs: model.predict(obs, deterministic=True)[0], cfg)


def _register() -> None:
    """Make `--controller ppo:PATH` load through this module (the study does not import RL)."""

    POLICY_LOADERS["ppo"] = load_driver


_register()
