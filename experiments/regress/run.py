"""Running a suite (one study) and its baseline file.

A baseline (`experiments/configs/regress_<suite>_baseline.json`, written by
`optigeo regress --suite S --update-baseline`):

    {"written_by": "optigeo regress", "suite": name, "git": commit that ran it,
     "setup": suite_setup(...)  (scenes, trials, seed, sensor preset and parameters,
                                 navigation profile and parameters, trial config),
     "sources": {label: {"spec", "trials", "success", "success_rate", "ci95"}},
     "trials": [{"scene", "trial", "seed", "source" (label), "outcome", "collided_with",
                 "collided_class", "time_s", "path_length"}]}
"""

from __future__ import annotations

from pathlib import Path

from experiments.regress.gate import counts, trial_key
from experiments.regress.suite import Suite
from experiments.stress.sources import Source, display_spec
from experiments.study.runner import StudyConfig, read_log, run_study
from experiments.study.stats import wilson_interval
from optigeo.atomic import read_json_object

BASELINE_TRIAL_KEYS = ("scene", "trial", "seed", "source", "outcome", "collided_with", "collided_class", "time_s",
                       "path_length")


def study_config(suite: Suite, sources: tuple[Source, ...], workers: int) -> StudyConfig:
    """The suite as a study of these sources."""
    return StudyConfig(scenes=suite.scenes, trials=suite.trials, sources=tuple(s.spec for s in sources),
                       seed=suite.seed, workers=workers, trial=suite.trial_config())


def run_suite(suite: Suite, sources: tuple[Source, ...], workers: int, study_dir: Path,
              progress: bool = True) -> tuple[list[dict], dict]:
    """Run the suite's study into `study_dir`; (trial rows with `source` = label and wall_s, results.json)."""
    results = run_study(study_config(suite, sources, workers), study_dir, progress=progress)
    label = {s.spec: s.label for s in sources}
    wall = {trial_key(r): r.get("wall_s") for r in read_log(study_dir / "trials.jsonl")}
    rows = []
    for r in results["trials"]:
        rows.append({**r, "wall_s": wall.get(trial_key(r)), "source": label[r["source"]]})
    return rows, results


def make_baseline(suite: Suite, setup: dict, sources: tuple[Source, ...], rows: list[dict], git: str) -> dict:
    """The baseline document of a run (see the module docstring)."""
    summary = {}
    for s in sources:
        k, n = counts(rows, s.label)
        summary[s.label] = {"spec": display_spec(s.spec), "trials": n, "success": k, "success_rate": k / n,
                            "ci95": list(wilson_interval(k, n))}
    trials = [{k: r.get(k) for k in BASELINE_TRIAL_KEYS} for r in sorted(rows, key=trial_key)]
    return {"suite": suite.name, "git": git, "setup": setup, "sources": summary, "trials": trials}


def load_baseline(path: Path) -> dict:
    """A baseline file; FileNotFoundError / ValueError naming the file and how to make one."""
    try:
        data = read_json_object(path, "baseline")
    except FileNotFoundError as exc:
        raise FileNotFoundError(f"{exc}; make it with --update-baseline") from None
    except ValueError as exc:
        raise ValueError(f"{exc}; remake it with --update-baseline") from None
    missing = [k for k in ("suite", "setup", "sources", "trials") if k not in data]
    if missing:
        raise ValueError(f"baseline {path} lacks {missing}; remake it with --update-baseline")
    return data
