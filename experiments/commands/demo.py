"""optigeo demo: the main job in miniature - a quick closed-loop study that writes a report."""

from __future__ import annotations

from pathlib import Path

HELP = "quick closed-loop study (a few trials per scene, every available source) with a report"

# A student model trained by `make student` (see README) is picked up when present.
DEFAULT_STUDENT = Path("models/optigeo-student.onnx")


def add_arguments(parser) -> None:
    parser.add_argument("--out", default="runs/demo", help="output folder (an earlier demo there is continued; "
                                                           "--force starts it over)")
    parser.add_argument("--trials", type=int, default=3, help="trials per scene")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--student", default=str(DEFAULT_STUDENT), help="ONNX student model, if present")
    parser.add_argument("--force", action="store_true", help="start over in an earlier demo's --out "
                                                             "(removes only the demo's own files)")


def run(args) -> int:
    import sys

    from experiments.study.runner import StudyConfig, run_study

    sources = ["sensor", "oracle"]
    if Path(args.student).is_file():
        sources.append(f"student:{args.student}")
    else:
        print(f"demo: no student model at {args.student}; running sensor and oracle only")
    cfg = StudyConfig(trials=args.trials, sources=tuple(sources), workers=args.workers)  # validates first
    try:
        results = run_study(cfg, args.out, resume=not args.force, force=args.force, command="demo")
    except ValueError as exc:
        if str(exc).startswith("--resume"):
            raise ValueError(f"{exc} (or pass --force to start the demo over)") from None
        raise
    for source, s in results["sources"].items():
        lo, hi = s["ci95"] or (0.0, 0.0)  # None: every trial errored
        print(f"{source:32s} {s['success']}/{s['trials']} success ({100 * lo:.0f}-{100 * hi:.0f}% CI)")
    print(f"demo report: {Path(args.out) / 'report.md'}")
    if results["errors"]:
        print(f"demo: {results['errors']} trials errored (see the report); rerun to retry them", file=sys.stderr)
        return 1
    return 0
