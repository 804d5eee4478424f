"""`optigeo rehab --teacher M --data IN --out OUT --tau 0.1`: a new dataset whose sensor labels
are replaced by the teacher's depth aligned to them (residual-trimmed scale-shift), and the
quality of both labels against the clean truth."""

from __future__ import annotations

import argparse

HELP = ("rehabilitate a dataset's sensor labels with a frozen teacher (residual-trimmed alignment) "
        "into a new dataset, and score both labels against the clean truth")
COMMAND = "rehab"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--teacher", required=True, help="teacher model: .onnx (optigeo export) or .pt checkpoint")
    parser.add_argument("--data", required=True, help="input dataset folder (index.txt + frame folders); only read")
    parser.add_argument("--out", required=True, help="new dataset folder (rerun to resume)")
    parser.add_argument("--tau", type=float, default=0.1, help="trimmed residual fraction in [0, 1) (paper: 0.1)")
    parser.add_argument("--tokens", type=int, default=None, help="teacher token budget for .pt (default: native size)")
    parser.add_argument("--threads", type=int, default=2, help="inference threads (>= 1)")


def format_quality(quality: dict | None) -> str:
    """The label-quality table: raw sensor vs rehabilitated label, per region."""
    if quality is None:
        return "label quality: no frame has a clean truth (depth_truth.npy); nothing to score"

    def cell(v, fmt):
        return "-" if v is None else format(v, fmt)

    lines = [f"label quality against the clean truth ({quality['frames']} frames, pooled over pixels, no alignment)",
             f"{'label':<14}{'region':<13}{'coverage':>9}{'AbsRel':>9}{'d1.05':>8}"]
    for label in ("sensor", "rehabilitated"):
        for region, q in quality[label].items():
            lines.append(f"{label:<14}{region:<13}{cell(q['coverage'], '9.3f')}{cell(q['abs_rel'], '9.4f')}"
                         f"{cell(q['delta_1.05'], '8.3f')}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from experiments.io import MARKER, claim_output_dir, clean_partial, create_output_dir
    from optigeo.rehab import CONFIG_FILE, QUALITY_FILE, RehabConfig, load_teacher, plan_rehab, run_rehab, \
        teacher_identity

    cfg = RehabConfig(tau=args.tau, tokens=args.tokens)
    if args.threads < 1:
        raise ValueError(f"--threads={args.threads}: expected >= 1")
    out = claim_output_dir(args.out, COMMAND, resume=True)
    identity = teacher_identity(args.teacher)
    plan = plan_rehab(args.data, out, cfg, identity)
    teacher, name = load_teacher(args.teacher, cfg.tokens, args.threads)
    create_output_dir(out, COMMAND)
    clean_partial(out, ("index.txt", "dataset.json", CONFIG_FILE, QUALITY_FILE, MARKER))
    for parent in sorted({(out / n).parent for n in plan.names}):
        clean_partial(parent)  # frame temporaries of a killed run
    info = run_rehab(plan, teacher, name, progress=True)
    c = info["counts"]
    print(f"rehab {args.data} -> {args.out}: {c['rehabilitated']} rehabilitated, {c['copied']} copied, "
          f"{c['failed']} failed (left out, listed in dataset.json), tau={cfg.tau}, teacher {name}")
    for f in info["failed"][:5]:
        print(f"  failed {f['frame']}: {f['reason']}")
    print(format_quality(info["label_quality"]))
    return 0
