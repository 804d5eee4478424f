"""optigeo demo: the main job in miniature - a quick closed-loop study that writes a report."""

from __future__ import annotations

from pathlib import Path

HELP = "quick closed-loop study (a few trials per scene, every available source) with a report"

# A student model trained by `make student` (see README) is picked up when present.
DEFAULT_STUDENT = Path("models/optigeo-student.onnx")


def add_arguments(parser) -> None:
    parser.add_argument("--out", default="runs/demo", help="output folder (replaced)")
    parser.add_argument("--trials", type=int, default=3, help="trials per scene")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--student", default=str(DEFAULT_STUDENT), help="ONNX student model, if present")


def run(args) -> int:
    import shutil

    from experiments.study.runner import StudyConfig, run_study

    sources = ["sensor", "oracle"]
    if Path(args.student).is_file():
        sources.append(f"student:{args.student}")
    else:
        print(f"demo: no student model at {args.student}; running sensor and oracle only")
    out = Path(args.out)
    if out.exists():
        shutil.rmtree(out)
    cfg = StudyConfig(trials=args.trials, sources=tuple(sources), workers=args.workers)
    results = run_study(cfg, out)
    for source, s in results["sources"].items():
        lo, hi = s["ci95"]
        print(f"{source:32s} {s['success']}/{s['trials']} success ({100 * lo:.0f}-{100 * hi:.0f}% CI)")
    print(f"demo report: {out / 'report.md'}")
    return 0
