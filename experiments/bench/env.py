"""optigeo bench env: environment steps per second of GlassNavEnv (one control tick per step).

Steps a fixed forward-and-turn command (resetting on episode end) and reports steps/s and
the mean reset time, for one env or several under gymnasium's AsyncVectorEnv.
"""

from __future__ import annotations

import time

HELP = "GlassNavEnv steps/s (default: sensor source, 424x240, one control tick per step)"


def add_arguments(parser) -> None:
    parser.add_argument("--scene", default="glass_obstacles", help="study scene")
    parser.add_argument("--source", default="sensor", help="depth source (sensor, oracle, student:..., custom:...)")
    parser.add_argument("--width", type=int, default=424)
    parser.add_argument("--height", type=int, default=240)
    parser.add_argument("--steps", type=int, default=200, help="timed steps (per env)")
    parser.add_argument("--envs", type=int, default=1, help="> 1: that many envs under AsyncVectorEnv")
    parser.add_argument("--rgb-depth", action="store_true", help="also return rgb and depth in the observation")


def run(args) -> int:
    if args.steps < 1:
        raise ValueError(f"--steps {args.steps}: must be >= 1")
    if not 1 <= args.envs <= 16:
        raise ValueError(f"--envs {args.envs}: expected 1..16")
    import functools

    import gymnasium as gym
    import numpy as np

    from experiments.gym import env_id, make_env

    kwargs = dict(source=args.source, width=args.width, height=args.height,
                  include_rgb=args.rgb_depth, include_depth=args.rgb_depth)
    name = env_id(args.scene)
    action = np.array([0.4, 0.2], dtype=np.float32)
    what = f"{name} source={args.source} {args.width}x{args.height} rgb/depth={'on' if args.rgb_depth else 'off'}"
    if args.envs == 1:
        env = make_env(name, **kwargs)
        t0 = time.perf_counter()
        env.reset(seed=0)
        resets, reset_s = 1, time.perf_counter() - t0
        t1 = time.perf_counter()
        for _ in range(args.steps):
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                t2 = time.perf_counter()
                env.reset()
                resets, reset_s = resets + 1, reset_s + time.perf_counter() - t2
        wall = time.perf_counter() - t1
        env.close()
        print(f"{what}: {args.steps / wall:.1f} env steps/s ({1e3 * wall / args.steps:.1f} ms/step incl. "
              f"{resets - 1} resets), reset {reset_s / resets:.2f} s")
        return 0
    # spawn: a forked child of a process that has rendered hangs in EGL
    venv = gym.vector.AsyncVectorEnv([functools.partial(make_env, name, **kwargs) for _ in range(args.envs)],
                                     context="spawn")
    t0 = time.perf_counter()
    venv.reset(seed=0)
    reset_s = time.perf_counter() - t0
    actions = np.tile(action, (args.envs, 1))
    t1 = time.perf_counter()
    for _ in range(args.steps):
        venv.step(actions)  # sub-envs reset themselves on episode end
    wall = time.perf_counter() - t1
    venv.close()
    print(f"{what}, {args.envs} envs (AsyncVectorEnv): {args.envs * args.steps / wall:.1f} env steps/s in total, "
          f"first reset {reset_s:.2f} s")
    return 0
