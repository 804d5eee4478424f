"""`optigeo rehab --teacher CKPT --data DIR --tau 0.1`: rewrite sensor labels with the aligned teacher."""

from __future__ import annotations

import argparse

HELP = "rehabilitate a dataset's sensor labels with a frozen teacher (residual-trimmed alignment)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--teacher", required=True, help="teacher checkpoint (optigeo.checkpoint format)")
    parser.add_argument("--data", required=True, help="dataset folder (index.txt + frame folders)")
    parser.add_argument("--tau", type=float, default=0.1, help="trimmed residual fraction in [0, 1) (paper: 0.1)")
    parser.add_argument("--tokens", type=int, default=None, help="teacher token budget (default: native size)")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads")


def run(args: argparse.Namespace) -> int:
    import torch

    from optigeo.checkpoint import load_model
    from optigeo.rehab import ModelTeacher, rehab_dataset

    torch.set_num_threads(args.threads)
    model = load_model(args.teacher)
    summary = rehab_dataset(args.data, ModelTeacher(model, args.tokens), args.tau,
                            teacher_name=f"{model.config.name}:{args.teacher}", progress=True)
    print(f"rehab {args.data}: {summary.rehabilitated} rehabilitated, {summary.already_done} already done, "
          f"{summary.no_sensor} without sensor depth, {summary.failed} failed (tau={args.tau})")
    return 0
