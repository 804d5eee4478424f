"""Versions of the study's files (results.json, trials.jsonl, study_setup.json).

Format 2 (RESULTS_FORMAT): `"format": 2` in results.json; a give-up of the
navigator is its own outcome `gave_up`; the trial config holds the navigation
stack (`nav`, `nav_profile`, `nav_overrides`, `controller`); study_setup.json
holds each source's identity; statistics leave errored trials out.

Format 1 (no "format" key; the studies up to the nav-profile change): a give-up
was outcome "timeout" with detail LEGACY_GAVE_UP, and the trial config had a
`goal_tolerance` instead of `nav`. `upgrade_row`, `upgrade_trial_config`,
`upgrade_setup` and `load_results` read format 1 as format 2, so old studies
still load, resume and report.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from experiments.study.stats import summarise
from experiments.study.trial import LEGACY_GAVE_UP, OUTCOMES
from planners.config import nav_config

RESULTS_FORMAT = 2
ROW_KEYS = ("scene", "trial", "source", "outcome")  # what every trials.jsonl row must hold


def upgrade_row(row: dict) -> dict:
    """A trials.jsonl / results.json trial row in format 2 (a copy)."""
    row = dict(row)
    if row.get("outcome") == "timeout" and row.get("detail") == LEGACY_GAVE_UP:
        row["outcome"] = "gave_up"
    return row


def check_row(row, where: str) -> dict:
    """`row` if it is a trial row (an object with ROW_KEYS and a known outcome); ValueError naming `where`."""
    if not isinstance(row, dict):
        raise ValueError(f"{where}: expected a JSON object (one trial), got {type(row).__name__}")
    missing = [k for k in ROW_KEYS if k not in row]
    if missing:
        raise ValueError(f"{where}: trial row lacks {missing}")
    if row["outcome"] not in OUTCOMES:
        raise ValueError(f"{where}: outcome {row['outcome']!r} is not one of {list(OUTCOMES)}")
    return row


def upgrade_trial_config(trial: dict) -> dict:
    """A TrialConfig dict (results.json config.trial, study_setup.json trial) in format 2."""
    if "nav" in trial:
        return trial
    trial = dict(trial)
    tolerance = trial.pop("goal_tolerance", None)
    # format 1 ran the legacy stack; its goal_tolerance was the success radius
    legacy = nav_config("legacy")
    overrides = {} if tolerance in (None, legacy.xy_goal_tolerance) else {"xy_goal_tolerance": tolerance}
    trial["nav_profile"] = "legacy"
    trial["nav_overrides"] = [list(kv) for kv in overrides.items()]
    trial["controller"] = ""
    trial["nav"] = json.loads(json.dumps(asdict(nav_config("legacy", overrides))))
    return trial


def upgrade_setup(setup: dict) -> dict:
    """study_setup.json in format 2 (format 1 recorded no source identities)."""
    setup = dict(setup)
    setup["trial"] = upgrade_trial_config(setup.get("trial", {}))
    setup.setdefault("sources", {})
    return setup


def load_results(path: str | Path) -> dict:
    """results.json of any format, as format 2 (trial rows upgraded, outcomes recounted).

    Raises ValueError naming the file when it is not a study's results.json.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("trials"), list) or "config" not in data:
        raise ValueError(f"{path}: not a study results.json (no config / trials)")
    fmt = data.get("format", 1)
    if not isinstance(fmt, int) or fmt > RESULTS_FORMAT:
        raise ValueError(f"{path}: results format {fmt!r} is newer than this code reads ({RESULTS_FORMAT})")
    if fmt == RESULTS_FORMAT:
        return data
    trials = [upgrade_row(check_row(t, f"{path}: trial {i}")) for i, t in enumerate(data["trials"])]
    config = dict(data["config"])
    config["trial"] = upgrade_trial_config(config.get("trial", {}))
    sources = list(data.get("sources") or dict.fromkeys(t["source"] for t in trials))
    return {**data, "format": RESULTS_FORMAT, "config": config, "trials": trials,
            "sources": summarise(trials, sources, list(config.get("scenes", []))),
            "trial_git": data.get("trial_git", [data.get("git", "unknown")])}
