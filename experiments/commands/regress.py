"""optigeo regress: run a fixed, seeded suite and fail (exit 1) when it regressed against its baseline."""

from __future__ import annotations

HELP = "closed-loop regression gate: a seeded suite against its committed baseline, JUnit report"


def add_arguments(parser) -> None:
    parser.add_argument("--suite", default="ci",
                        help="suite name (experiments/configs/regress_<name>.json) or a suite's .json file")
    parser.add_argument("--baseline", metavar="FILE",
                        help="baseline file (default: beside the suite's file, regress_<suite>_baseline.json)")
    parser.add_argument("--update-baseline", action="store_true",
                        help="run the suite and write its baseline instead of comparing (after an intended change)")
    parser.add_argument("--junit", metavar="FILE", help="write a JUnit XML report (one test case per trial)")
    parser.add_argument("--sources", help="compare only these sources (labels of the suite), or run another spec "
                                          "in a source's row: LABEL=SPEC (e.g. student=student:new.onnx)")
    parser.add_argument("--workers", type=int, default=2, help="trials in parallel processes (results do not change)")
    parser.add_argument("--out", help="keep the suite's study in this folder (default: a temporary one, removed)")
    parser.add_argument("--force", action="store_true", help="with --out: overwrite an earlier regress output there")


def _check_sources(args, suite, baseline, baseline_file):
    from experiments.stress.sources import parse_sources

    own = parse_sources(",".join(suite.sources), flag=f"suite {suite.name!r} sources")
    sources = parse_sources(args.sources) if args.sources else own
    if args.update_baseline and sources != own:
        raise ValueError(f"--update-baseline records the suite's own sources ({', '.join(suite.sources)}); "
                         "drop --sources")
    if baseline is not None:
        unknown = [s.label for s in sources if s.label not in baseline["sources"]]
        if unknown:
            raise ValueError(f"--sources: {unknown} not in baseline {baseline_file}; its sources: "
                             f"{sorted(baseline['sources'])}")
    return sources


def _baseline(args, suite, setup):
    """(baseline file, its content or None with --update-baseline), checked against this setup."""
    from pathlib import Path

    from experiments.io import claim_output_file
    from experiments.regress.run import load_baseline
    from experiments.regress.suite import baseline_path, check_same_setup

    path = Path(args.baseline) if args.baseline else baseline_path(args.suite)
    if args.update_baseline:
        path = claim_output_file(path, "regress", flag="--baseline", force=True)
        if path.is_file():
            try:
                old = load_baseline(path).get("setup", {})
            except ValueError:
                old = {}
            print(f"replacing baseline {path} (navigation profile {old.get('nav_profile')!r}, sensor "
                  f"{old.get('sensor')!r}) with one of navigation profile {setup['nav_profile']!r}, sensor "
                  f"{setup['sensor']!r}")
        return path, None
    baseline = load_baseline(path)
    if baseline["suite"] != suite.name:
        raise ValueError(f"baseline {path} is of suite {baseline['suite']!r}, not {suite.name!r}")
    check_same_setup(baseline, setup, path)
    return path, baseline


def _print_summary(suite, rows, labels, baseline, findings, elapsed: float) -> int:
    from experiments.regress.gate import counts

    for label in labels:
        k, n = counts(rows, label)
        then = f" (baseline {baseline['sources'][label]['success']}/{baseline['sources'][label]['trials']})" \
            if baseline else ""
        print(f"{label:10s} success {k}/{n}{then}")
    for f in findings:
        print(f"FAIL {f.message}")
    if findings:
        kinds = {k: sum(f.kind == k for f in findings) for k in ("trial", "error", "rate")}
        print(f"regress {suite.name}: FAILED in {elapsed:.0f} s: {kinds['trial']} trial outcome(s) changed, "
              f"{kinds['error']} errored, {kinds['rate']} source(s) below the baseline beyond the tolerance"
              + ("; the baseline was not written" if baseline is None else ""))
        return 1
    what = "baseline made from" if baseline is None else "as in the baseline:"
    print(f"regress {suite.name}: passed in {elapsed:.0f} s, {what} {len(rows)} trials, sources {', '.join(labels)}")
    return 0


def run(args) -> int:
    import tempfile
    import time
    from pathlib import Path

    from experiments.io import (claim_output_dir, claim_output_file, create_output_dir, remove_outputs,
                                write_output_file, write_output_json)
    from experiments.regress.gate import compare, error_finding
    from experiments.regress.junit import junit_xml, written_here
    from experiments.regress.run import make_baseline, run_suite, study_config
    from experiments.regress.suite import load_suite, suite_setup
    from experiments.stress.sources import display_spec
    from experiments.study.runner import validate

    suite = load_suite(args.suite)
    setup = suite_setup(suite)
    baseline_file, baseline = _baseline(args, suite, setup)
    sources = _check_sources(args, suite, baseline, baseline_file)
    junit = claim_output_file(args.junit, "regress", flag="--junit", force=True, owned=written_here) \
        if args.junit else None
    out = claim_output_dir(args.out, "regress", force=args.force) if args.out else None
    validate(study_config(suite, sources, args.workers))  # scenes, sensor, sources: before anything is made
    for s in sources:
        own = baseline["sources"][s.label]["spec"] if baseline else None
        if own is not None and display_spec(s.spec) != own:
            print(f"note: source {s.label} runs {s.spec!r} (the baseline ran {own!r})")

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="optigeo-regress-") as tmp:
        if out is not None:
            create_output_dir(out, "regress")
            if args.force:
                remove_outputs(out, ["study"])
        rows, results = run_suite(suite, sources, args.workers, (out or Path(tmp)) / "study")
    labels = [s.label for s in sources]
    if baseline is None:
        findings = [error_finding(r) for r in rows if r["outcome"] == "error"]
        if not findings:
            write_output_json(baseline_file, "regress", make_baseline(suite, setup, sources, rows, results["git"]))
            print(f"baseline written: {baseline_file}")
    else:
        findings = compare(baseline, rows, labels)
    if junit is not None:
        write_output_file(junit, junit_xml(suite.name, rows, labels, findings))
    return _print_summary(suite, rows, labels, baseline, findings, time.perf_counter() - t0)
