"""`optigeo train --config FILE [--resume]`: run optigeo.train.train on a JSON TrainConfig."""

from __future__ import annotations

import argparse

HELP = "train a point-map model from a JSON TrainConfig (optionally resuming from OUT/last.pt)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="JSON file of TrainConfig fields")
    parser.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    parser.add_argument("--steps", type=int, default=None, help="override the total number of steps")
    parser.add_argument("--out", default=None, help="override the output folder")


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from optigeo.train import TrainConfig, train

    cfg = TrainConfig.from_json(args.config)
    changes = {k: v for k, v in (("steps", args.steps), ("out", args.out)) if v is not None}
    if changes:
        cfg = dataclasses.replace(cfg, **changes)
    res = train(cfg, resume=args.resume)
    print(f"trained {cfg.model}: steps {res.start_step}->{res.final_step}, "
          f"loss {res.losses[0] if res.losses else float('nan'):.4f} -> "
          f"{res.losses[-1] if res.losses else float('nan'):.4f}, {res.sec_per_step:.3f} s/step, "
          f"checkpoint {res.checkpoint}")
    return 0
