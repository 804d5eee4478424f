"""`optigeo train --config FILE [--resume]`: run optigeo.train.train on a JSON TrainConfig."""

from __future__ import annotations

import argparse

HELP = "train a point-map model from a JSON TrainConfig (optionally resuming from OUT/last.pt)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="JSON file of TrainConfig fields")
    parser.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    parser.add_argument("--steps", type=int, default=None, help="override the total number of steps")
    parser.add_argument("--out", default=None, help="override the output folder")
    parser.add_argument("--force", action="store_true", help="start over in an earlier training run's folder "
                                                             "(removes only the files training writes)")


COMMAND = "train"
TRAIN_OUTPUTS = ("config.json", "last.pt", "losses.jsonl", "tb")  # what optigeo.train writes in its out


def _is_old_run(path) -> bool:
    """An unmarked folder holding only what training writes (a run from before markers, or
    one killed before its marker was written)."""
    import os

    return (path / "config.json").is_file() and all(e in TRAIN_OUTPUTS or e.startswith(".") for e in os.listdir(path))


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from experiments.io import claim_output_dir, create_output_dir, remove_outputs
    from optigeo.train import TrainConfig, train

    cfg = TrainConfig.from_json(args.config)
    changes = {k: v for k, v in (("steps", args.steps), ("out", args.out)) if v is not None}
    if changes:
        cfg = dataclasses.replace(cfg, **changes)
    out = claim_output_dir(cfg.out, COMMAND, force=args.force, resume=args.resume, resumable=True,
                           adopt=_is_old_run)
    if args.force and out.is_dir() and any(out.iterdir()):  # claimed: our marker, or only training's files
        create_output_dir(out, COMMAND)
        remove_outputs(out, TRAIN_OUTPUTS)
    res = train(cfg, resume=args.resume)
    create_output_dir(out, COMMAND)  # after training started, so a rejected run creates nothing
    print(f"trained {cfg.model}: steps {res.start_step}->{res.final_step}, "
          f"loss {res.losses[0] if res.losses else float('nan'):.4f} -> "
          f"{res.losses[-1] if res.losses else float('nan'):.4f}, {res.sec_per_step:.3f} s/step, "
          f"checkpoint {res.checkpoint}")
    return 0
