"""The PPO run's configuration (no heavy imports: the CLI builds its parser from the defaults)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PPOConfig:
    """A PPO run. The environment fields go into GlassNavConfig; the rest are PPO's.

    Attributes:
        scene: training scene (ENV_SCENES). source: depth source in the loop.
        timesteps: environment steps in total (over all envs); the default takes about
            25 min on this 2-core machine when it is otherwise idle (~10 steps/s).
        max_minutes: wall-clock cap; training stops (and saves) at whichever comes first,
            `timesteps` or this, and train_config.json records the steps reached.
        seed: seeds PPO, the policy initialisation and every env's world draws.
        n_envs: environments stepped in subprocesses (one per core).
        time_limit: simulated seconds per training episode (evaluation uses the study's).
        action_repeat: control ticks per decision (2 = one decision per perception frame).
        width, height: training camera; the policy sees only the costmap, which a half-size
            frame marks alike at a third less render time (evaluation uses the study's 424x240).
        reverse: allow backing up (False: 0 <= vx, forward and turning only).
        nav_profile: the navigation stack whose costmap the policy sees
            (`planners.config.NAV_PROFILES`; default the study's).
        n_steps, batch_size, n_epochs, learning_rate, gamma, gae_lambda, ent_coef,
        clip_range: PPO's (stable-baselines3 names); n_steps is per env.
        log_std_init: initial log standard deviation of the Gaussian policy (normalised actions).
        checkpoint_every: steps between checkpoints.
    """

    scene: str = "glass_obstacles"
    source: str = "oracle"
    timesteps: int = 20_480
    max_minutes: float = 28.0
    seed: int = 0
    n_envs: int = 2
    time_limit: float = 40.0
    action_repeat: int = 2
    width: int = 212
    height: int = 120
    reverse: bool = False
    nav_profile: str = ""  # "" = planners.config.DEFAULT_NAV_PROFILE
    n_steps: int = 128
    batch_size: int = 64
    n_epochs: int = 10
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    ent_coef: float = 0.0
    clip_range: float = 0.2
    log_std_init: float = -0.5
    checkpoint_every: int = 4096

    def __post_init__(self) -> None:
        from experiments.gym.config import ENV_SCENES

        if self.scene not in ENV_SCENES:
            raise ValueError(f"PPOConfig.scene: {self.scene!r} is not one of {list(ENV_SCENES)}")
        for name, lo, hi in (("timesteps", 1, 10**9), ("seed", 0, 2**31 - 1), ("n_envs", 1, 64),
                             ("n_steps", 8, 100_000), ("batch_size", 2, 100_000), ("n_epochs", 1, 1000),
                             ("checkpoint_every", 1, 10**9)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise ValueError(f"PPOConfig.{name}: {v!r} must be an integer in [{lo}, {hi}]")
        for name, lo, hi in (("learning_rate", 1e-8, 1.0), ("gamma", 0.0, 1.0), ("gae_lambda", 0.0, 1.0),
                             ("ent_coef", 0.0, 1.0), ("clip_range", 0.01, 1.0), ("log_std_init", -5.0, 2.0),
                             ("max_minutes", 0.1, 10_000.0)):
            v = getattr(self, name)
            if not lo <= v <= hi:
                raise ValueError(f"PPOConfig.{name}: {v!r} is outside [{lo}, {hi}]")
        if (self.n_steps * self.n_envs) % self.batch_size:
            raise ValueError(f"PPOConfig.batch_size: {self.batch_size} must divide n_steps * n_envs = "
                             f"{self.n_steps * self.n_envs}")
        self.env_config()  # validates source, time_limit, action_repeat

    def env_config(self):
        """The training GlassNavConfig: costmap + goal, normalised actions, fresh worlds per episode."""
        from experiments.gym.config import GlassNavConfig
        from planners.config import DEFAULT_NAV_PROFILE, nav_config

        return GlassNavConfig(nav=nav_config(self.nav_profile or DEFAULT_NAV_PROFILE), scene=self.scene, source=self.source, time_limit=self.time_limit,
                              action_repeat=self.action_repeat, width=self.width, height=self.height,
                              reverse=self.reverse, normalized_actions=True)
