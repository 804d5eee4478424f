"""`optigeo pipeline --config experiments/configs/<name>.json`: data -> teacher -> rehab ->
student -> export -> eval, each step cached by its inputs and resumable."""

from __future__ import annotations

import argparse

HELP = ("run the paper's recipe end to end (data, teacher, rehab, student, export, eval); "
        "a rerun skips finished steps and resumes an interrupted one")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="pipeline JSON (experiments/configs/pipeline_*.json)")
    parser.add_argument("--dry-run", action="store_true", help="print every step's commands and state; run nothing")
    parser.add_argument("--check-training", metavar="OUT", default=None,
                        help="build the config's teacher and student and run one training step of each (with its "
                             "DDP ranks) on a tiny generated dataset in OUT; nothing else runs")
    parser.add_argument("--check-procs", type=int, default=2, metavar="N",
                        help="with --check-training: at most N ranks per step (default 2)")
    parser.add_argument("--check-stages", default="teacher,student",
                        help="with --check-training: the stages to check (default teacher,student)")
    parser.add_argument("--ship", metavar="DIR", default=None,
                        help="after the run, copy the student ONNX and its model card into DIR "
                             "(models/: optigeo-student.onnx, optigeo-student.card.json, README.md); with --report, "
                             "ship once the shipped model is evaluated, without running the rest")
    parser.add_argument("--only", metavar="STEPS", default=None,
                        help="comma list of step names (see --dry-run) to run, e.g. one ablation's "
                             "student-base,export-base,eval-base in a second process beside the main run; "
                             "their inputs must be done. The run without --only writes the report")
    parser.add_argument("--report", action="store_true",
                        help="write report.md from the steps done so far (a run still going, or one to finish "
                             "another day); run nothing")
    parser.add_argument("--inline", action="store_true",
                        help="run every command in this process (no interpreter start-up per command)")


def run_inline(argv: list[str], log) -> int:
    """`optigeo *argv` in this process, its output appended to `log` (a Runner of
    experiments.pipeline.runner). torch must be imported before any renderer runs in
    the process (llvmpipe, then triton, crashes: docs/NOTES), as `run` does."""
    import contextlib
    import shlex

    from experiments.cli import main

    with open(log, "a") as f, contextlib.redirect_stdout(f), contextlib.redirect_stderr(f):
        print(f"$ optigeo {shlex.join(argv)}", flush=True)
        try:
            return main(argv)
        except SystemExit as exc:  # argparse rejected the argv
            return int(exc.code or 0)


def _stop_on_sigterm(signum, frame) -> None:
    # An exception in the waiting parent makes subprocess.run kill the running command, so
    # `kill PID` of a pipeline does not leave its training running on (its checkpoints are
    # atomic: a rerun resumes).
    raise SystemExit(128 + signum)


def run(args: argparse.Namespace) -> int:
    import signal
    from pathlib import Path

    from experiments.pipeline.config import load_config
    from experiments.pipeline.runner import run_child, run_pipeline
    from experiments.pipeline.steps import build_steps, commands

    cfg = load_config(args.config)
    signal.signal(signal.SIGTERM, _stop_on_sigterm)
    if args.check_training is not None:
        from experiments.pipeline.check import check_training

        result = check_training(cfg, args.check_training, run_child, args.check_procs,
                                stages=tuple(x for x in args.check_stages.split(",") if x))
        for s in result["stages"]:
            print(f"{s['stage']}: {s['model']}, {s['ranks']} rank(s) (config: {s['config_ranks']}), one step in "
                  f"{s['wall_s']} s, loss {s['loss']}")
        print(f"peak RSS of a rank: {result['peak_rss_gib']} GiB; written to {args.check_training}")
        return 0
    if args.dry_run:
        for step in build_steps(cfg, Path(cfg.out).resolve()):
            state = "done" if step.done() else "to run"
            print(f"{step.name} [{state}] {step.folder}")
            for argv in commands(step):
                print("  optigeo " + " ".join(argv))
        return 0
    if args.report:
        from experiments.pipeline.runner import write_progress_report

        path, done, total = write_progress_report(cfg)
        print(f"pipeline {cfg.name}: {done} of {total} steps done; report: {path}")
        if args.ship is not None:
            _ship(cfg, args.ship)
        return 0
    if args.inline:
        import torch  # noqa: F401  (before any renderer: see run_inline)
    only = None if args.only is None else {x.strip() for x in args.only.split(",") if x.strip()}
    if only is not None and (not only or args.ship is not None):
        raise ValueError("--only: expected step names (see --dry-run), and not with --ship")
    result = run_pipeline(cfg, runner=run_inline if args.inline else run_child, only=only)
    ran = [s["name"] for s in result["steps"] if s["status"] == "ran"]
    print(f"pipeline {cfg.name}: {len(ran)} steps ran ({', '.join(ran) or 'none'}), "
          f"{len(result['steps']) - len(ran)} cached, {result['wall_s']} s"
          + ("" if only is not None else f"; report: {Path(cfg.out) / 'report.md'}"))
    if args.ship is not None:
        _ship(cfg, args.ship)
    return 0


def _ship(cfg, dest: str) -> None:
    from pathlib import Path

    from experiments.pipeline.card import ship
    from experiments.pipeline.steps import build_steps, shipped

    export = shipped({s.name: s for s in build_steps(cfg, Path(cfg.out).resolve())})[1]
    for path in ship(export.folder, dest):
        print(f"shipped {path}")
