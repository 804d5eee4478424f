"""Evaluate a policy (a trained PPO or `random`) on the study's seeded worlds of one scene.

Episode i runs on world seed `trial_seed(seed, i)`, the world of the study's trial i, with
the study's time limit, so PPO, random and the classical stack meet identical worlds.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm import tqdm

from experiments.gym.config import GlassNavConfig
from experiments.gym.env import GlassNavEnv
from experiments.gym.observation import action_space
from experiments.io import write_output_json
from experiments.rl.config import PPOConfig
from experiments.rl.train import load_env_config
from experiments.study.stats import wilson_interval
from experiments.study.trial import trial_seed
from planners.config import DEFAULT_NAV_PROFILE, nav_config

RANDOM = "random"


@dataclass(frozen=True)
class EvalResult:
    """Outcomes of `trials` episodes; ci95 is the Wilson interval of the success rate."""

    policy: str
    scene: str
    source: str
    nav_profile: str
    trials: int
    success: int
    ci95: tuple[float, float]
    outcomes: dict
    episodes: list = field(default_factory=list)  # per trial: world_seed, outcome, time_s, path_length, return

    def line(self) -> str:
        lo, hi = self.ci95
        return (f"{self.policy}: success {self.success}/{self.trials} = {100 * self.success / self.trials:.1f}% "
                f"(95% CI {100 * lo:.1f}-{100 * hi:.1f}%), outcomes {self.outcomes}")


def _policy(policy: str, cfg: GlassNavConfig, seed: int) -> tuple[Callable[[dict], np.ndarray], GlassNavConfig]:
    """(obs -> action, the environment config the policy acts in): the trained setup (a
    random policy: PPOConfig's) on `cfg`'s scene, source, camera, stack and time limit."""
    if policy == RANDOM:

        trained = PPOConfig().env_config()
        space = action_space(trained)
        space.seed(seed)
        act = lambda obs: space.sample()  # noqa: E731
    else:
        from stable_baselines3 import PPO


        path = Path(policy)
        if not path.is_file():
            raise FileNotFoundError(f"--policy {policy}: no such file (a model.zip from `optigeo rl train`, "
                                    "or 'random')")
        trained = load_env_config(path, cfg.nav)
        model = PPO.load(str(path), device="cpu")
        act = lambda obs: model.predict(obs, deterministic=True)[0]  # noqa: E731
    env_cfg = replace(trained, scene=cfg.scene, source=cfg.source, time_limit=cfg.time_limit, world_seed=None,
                      sensor=cfg.sensor, width=cfg.width, height=cfg.height, fovy_deg=cfg.fovy_deg, nav=cfg.nav)
    return act, env_cfg


def evaluate(policy: str, scene: str, trials: int, seed: int = 0, source: str = "oracle",
             time_limit: float = 90.0, progress: bool = True, nav_profile: str = "") -> EvalResult:
    """Run `trials` episodes of `policy` ('random' or a model.zip path) on `scene`, on the
    navigation stack `nav_profile` ("" = the study's default profile).

    Raises ValueError / FileNotFoundError for a bad scene, source, policy or count (before any episode).
    """
    import torch


    if not 1 <= trials <= 10_000:
        raise ValueError(f"--trials {trials}: expected 1..10000")
    if seed < 0:
        raise ValueError(f"--seed {seed}: expected >= 0")
    torch.set_num_threads(1)

    profile = nav_profile or DEFAULT_NAV_PROFILE
    # the study's camera and sensor
    base = GlassNavConfig(scene=scene, source=source, time_limit=time_limit, nav=nav_config(profile))
    act, env_cfg = _policy(policy, base, seed)
    env = GlassNavEnv(**env_cfg.kwargs())
    episodes = []
    bar = _progress(trials, policy) if progress else None
    try:
        for i in range(trials):
            obs, info = env.reset(seed=seed * 100_000 + i, options={"world_seed": trial_seed(seed, i)})
            ret, done = 0.0, False
            while not done:
                obs, reward, terminated, truncated, info = env.step(act(obs))
                ret += reward
                done = terminated or truncated
            episodes.append({"world_seed": info["world_seed"], "outcome": info["outcome"],
                             "time_s": round(info["time"], 4), "path_length": round(info["path_length"], 4),
                             "collided_with": info["collided_with"], "return": round(ret, 4)})
            if bar:
                bar.update(1)
    finally:
        env.close()
        if bar:
            bar.close()
    k = sum(e["outcome"] == "success" for e in episodes)
    outcomes = {o: sum(e["outcome"] == o for e in episodes) for o in ("success", "collision", "timeout", "gave_up")}
    return EvalResult(policy, scene, source, profile, trials, k, wilson_interval(k, trials), outcomes, episodes)


def _progress(total: int, what: str):

    return tqdm(total=total, desc=f"eval {what}", unit="episode")


def write_result(result: EvalResult, path: str | Path) -> None:
    """eval.json: the result with every episode."""

    write_output_json(Path(path), "rl eval", json.loads(json.dumps(asdict(result))))
