"""optigeo rl train | eval: the PPO baseline on the gymnasium environment (needs the rl extra)."""

from __future__ import annotations

import argparse

HELP = "reinforcement-learning baseline: train PPO on costmap + goal, evaluate it (or a random policy)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from dataclasses import fields
    from types import SimpleNamespace

    from experiments.rl.config import PPOConfig

    # the defaults, without constructing (validation imports gymnasium)
    d = SimpleNamespace(**{f.name: f.default for f in fields(PPOConfig)})
    sub = parser.add_subparsers(dest="rl_command", required=True, metavar="WHAT")
    tr = sub.add_parser("train", help="train PPO (MultiInputPolicy) with a progress bar, TensorBoard logs and "
                                      "checkpoints", description="train PPO on one scene; writes DIR/model.zip")
    tr.add_argument("--scene", default=d.scene, help="training scene: a study scene or glass_obstacles_bare")
    tr.add_argument("--source", default=d.source, help="depth source in the loop (sensor, oracle, student:..., "
                                                       "custom:...)")
    tr.add_argument("--timesteps", type=int, default=d.timesteps, help="environment steps in total")
    tr.add_argument("--max-minutes", type=float, default=d.max_minutes,
                    help="wall-clock cap: stop and save at whichever comes first")
    tr.add_argument("--seed", type=int, default=d.seed, help="seeds PPO and the training worlds")
    tr.add_argument("--envs", type=int, default=d.n_envs, help="environments in subprocesses")
    tr.add_argument("--nav-profile", default="", help="navigation stack whose costmap the policy sees "
                                                      "(default: the study's default profile)")
    tr.add_argument("--out", required=True, help="output folder (model.zip, env.json, checkpoints/, tb/)")
    tr.add_argument("--no-progress", action="store_true", help="no progress bar")
    ev = sub.add_parser("eval", help="success with a Wilson interval on the study's seeded worlds",
                        description="run a policy on the worlds of the study's trials 0..N-1 of one scene")
    ev.add_argument("--policy", required=True, help="DIR/model.zip from `optigeo rl train`, or 'random'")
    ev.add_argument("--scene", default=d.scene, help="a study scene or glass_obstacles_bare")
    ev.add_argument("--trials", type=int, default=20, help="episodes (world seeds of study trials 0..N-1)")
    ev.add_argument("--seed", type=int, default=0, help="the study's base seed")
    ev.add_argument("--source", default="oracle", help="depth source in the loop")
    ev.add_argument("--time-limit", type=float, default=90.0, help="simulated seconds per episode (the study's)")
    ev.add_argument("--nav-profile", default="", help="navigation stack (default: the study's default profile)")
    ev.add_argument("--out", default=None, help="write the result with every episode to this JSON file")
    ev.add_argument("--force", action="store_true", help="overwrite an --out file an earlier `rl eval` wrote")


def _train(args) -> int:
    from experiments.rl.config import PPOConfig
    from experiments.rl.train import train

    from experiments.io import claim_output_dir, create_output_dir
    from planners.depth_sources import make_depth_source

    cfg = PPOConfig(scene=args.scene, source=args.source, timesteps=args.timesteps, max_minutes=args.max_minutes,
                    seed=args.seed, n_envs=args.envs, nav_profile=args.nav_profile)
    make_depth_source(cfg.source)  # a bad source fails before anything is created
    out = claim_output_dir(args.out, "rl train")  # a trained folder is never trained over
    res = train(cfg, create_output_dir(out, "rl train"), progress_bar=not args.no_progress)
    rate = "n/a" if res.success_rate_last is None else f"{100 * res.success_rate_last:.1f}%"
    cap = " (stopped at --max-minutes)" if res.hit_time_cap else ""
    print(f"trained PPO on {cfg.scene} ({cfg.source}): {res.timesteps} steps in {res.wall_s:.0f} s{cap}; "
          f"training episodes {res.outcomes}; success over the last 100: {rate}; policy {res.model}")
    return 0


def _eval(args) -> int:
    from experiments.gym.config import ENV_SCENES
    from experiments.rl.evaluate import evaluate, write_result

    from experiments.io import claim_output_file

    if args.scene not in ENV_SCENES:
        raise ValueError(f"--scene {args.scene!r}: expected one of {list(ENV_SCENES)}")
    out = claim_output_file(args.out, "rl eval", flag="--out", force=args.force) if args.out else None
    result = evaluate(args.policy, args.scene, args.trials, args.seed, args.source, args.time_limit,
                      nav_profile=args.nav_profile)
    print(f"{args.scene} ({args.source}, nav profile {result.nav_profile}), world seeds of trials "
          f"0..{args.trials - 1} (base seed {args.seed})")
    print(result.line())
    if out is not None:
        write_result(result, out)
    return 0


def run(args) -> int:
    return {"train": _train, "eval": _eval}[args.rl_command](args)
