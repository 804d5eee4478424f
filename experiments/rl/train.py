"""PPO (stable-baselines3, MultiInputPolicy) on the costmap + goal observation.

`train(cfg, out)` writes into `out`:
    model.zip            the final policy (stable-baselines3 format)
    env.json             the GlassNavConfig it was trained on (the driver rebuilds observations from it)
    train_config.json    this PPOConfig, the git commit, wall time
    checkpoints/         model_<steps>_steps.zip every `checkpoint_every` steps
    tb/                  TensorBoard logs (rollout/ep_rew_mean, rollout/success_rate, train/...)
"""

from __future__ import annotations

import functools
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from experiments.gym.config import GlassNavConfig
from experiments.rl.config import PPOConfig
from experiments.gym.env import GlassNavEnv
from experiments.io import atomic_write_json, ensure_writable_dir
from experiments.study.runner import git_commit
from planners.depth_sources import make_depth_source


@dataclass(frozen=True)
class TrainResult:
    model: Path
    timesteps: int
    wall_s: float
    outcomes: dict  # training episodes by outcome
    hit_time_cap: bool
    success_rate_last: float | None  # over the last (up to) 100 training episodes


def _make(env_cfg: dict):
    """An env factory for the vector env (module-level, so subprocesses can unpickle it)."""
    from stable_baselines3.common.monitor import Monitor


    return Monitor(GlassNavEnv(**env_cfg), info_keywords=("is_success", "outcome"))


def _outcome_counter(max_minutes: float):
    """A callback counting finished training episodes by outcome (success, collision, timeout)
    that stops training after `max_minutes` of wall time."""
    from stable_baselines3.common.callbacks import BaseCallback

    class OutcomeCounter(BaseCallback):
        def __init__(self):
            super().__init__()
            self.counts: dict[str, int] = {}
            self.deadline = time.perf_counter() + 60.0 * max_minutes
            self.hit_time_cap = False

        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"]):
                if done:
                    key = str(info.get("outcome"))
                    self.counts[key] = self.counts.get(key, 0) + 1
            self.hit_time_cap = time.perf_counter() > self.deadline
            return not self.hit_time_cap

    return OutcomeCounter()


def train(cfg: PPOConfig, out: str | Path, progress_bar: bool = True) -> TrainResult:
    """Train PPO on `cfg` into `out` (created; an existing model.zip is an error)."""

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CheckpointCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    make_depth_source(cfg.source)  # a bad source fails here, before anything is created or spawned
    out = Path(out)
    if (out / "model.zip").exists():
        raise FileExistsError(f"{out / 'model.zip'} exists; choose another --out")
    out = ensure_writable_dir(out)
    torch.set_num_threads(1)  # the envs use the cores; a small MLP/CNN needs no more
    env_cfg = cfg.env_config()
    fns = [functools.partial(_make, env_cfg.kwargs()) for _ in range(cfg.n_envs)]
    venv = SubprocVecEnv(fns, start_method="spawn") if cfg.n_envs > 1 else DummyVecEnv(fns)
    venv.seed(cfg.seed)
    atomic_write_json(out / "env.json", env_cfg.to_dict())
    model = PPO("MultiInputPolicy", venv, n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.n_epochs,
                learning_rate=cfg.learning_rate, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, ent_coef=cfg.ent_coef,
                clip_range=cfg.clip_range, policy_kwargs={"log_std_init": cfg.log_std_init}, seed=cfg.seed,
                device="cpu", tensorboard_log=str(out / "tb"), verbose=1)
    checkpoints = CheckpointCallback(save_freq=max(1, cfg.checkpoint_every // cfg.n_envs),
                                     save_path=str(out / "checkpoints"), name_prefix="model")
    counter = _outcome_counter(cfg.max_minutes)
    t0 = time.perf_counter()
    try:
        model.learn(total_timesteps=cfg.timesteps, callback=[checkpoints, counter], progress_bar=progress_bar,
                    tb_log_name="ppo")
    finally:
        venv.close()
    wall = time.perf_counter() - t0
    model.save(out / "model.zip")
    successes = list(model.ep_success_buffer)
    result = TrainResult(out / "model.zip", int(model.num_timesteps), round(wall, 1), dict(counter.counts),
                         counter.hit_time_cap, sum(successes) / len(successes) if successes else None)
    atomic_write_json(out / "train_config.json", {"config": asdict(cfg), "git": git_commit(),
                                                  "timesteps": result.timesteps, "wall_s": result.wall_s,
                                                  "outcomes": result.outcomes, "hit_time_cap": result.hit_time_cap,
                                                  "success_rate_last": result.success_rate_last})
    return result


def load_env_config(model_path: str | Path, nav=None) -> GlassNavConfig:
    """The GlassNavConfig a policy was trained on (env.json beside model.zip), on the stack
    `nav` (default: the study's default profile; see GlassNavConfig.from_dict)."""
    path = Path(model_path).with_name("env.json")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no env.json beside the policy {model_path} (written by `optigeo rl train`)")
    return GlassNavConfig.from_dict(json.loads(path.read_text()), nav)


