"""`optigeo train --config FILE [--resume] [--nproc-per-node N]`: run optigeo.train.train on a
JSON TrainConfig; with N > 1 the command relaunches itself under `torchrun` (N DDP ranks on
this machine, gloo on CPU, nccl on GPUs)."""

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
    parser.add_argument("--nproc-per-node", type=int, default=1, metavar="N",
                        help="DDP ranks on this machine; > 1 launches the run under torchrun (default 1)")


COMMAND = "train"
TRAIN_OUTPUTS = ("config.json", "last.pt", "losses.jsonl", "tb")  # what optigeo.train writes in its out


def _is_old_run(path) -> bool:
    """An unmarked folder holding only what training writes (a run from before markers, or
    one killed before its marker was written)."""
    import os

    return (path / "config.json").is_file() and all(e in TRAIN_OUTPUTS or e.startswith(".") for e in os.listdir(path))


def _torchrun(args: argparse.Namespace) -> int:
    """This command again under `python -m torch.distributed.run`, one rank per process."""
    import subprocess
    import sys

    argv = ["train", "--config", args.config, *(["--resume"] if args.resume else []),
            *(["--force"] if args.force else []), *(["--steps", str(args.steps)] if args.steps is not None else []),
            *(["--out", args.out] if args.out is not None else [])]
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc-per-node={args.nproc_per_node}",
           "-m", "experiments.cli", *argv]
    print("$ " + " ".join(cmd), flush=True)
    return subprocess.run(cmd).returncode


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import os

    from experiments.io import claim_output_dir, create_output_dir, remove_outputs
    from optigeo.train import TrainConfig, train

    if not 1 <= args.nproc_per_node <= 1024:
        raise ValueError(f"--nproc-per-node={args.nproc_per_node}: expected 1..1024")
    cfg = TrainConfig.from_json(args.config)  # checked before any rank starts
    changes = {k: v for k, v in (("steps", args.steps), ("out", args.out)) if v is not None}
    if changes:
        cfg = dataclasses.replace(cfg, **changes)
    if args.nproc_per_node > 1 and "WORLD_SIZE" not in os.environ:
        return _torchrun(args)
    if int(os.environ.get("RANK", "0")) != 0:  # rank 0 owns the output folder; the others only train
        train(cfg, resume=args.resume)
        return 0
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
