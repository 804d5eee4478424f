"""What a study's trials depend on, checked before anything runs: the inputs are valid,
no source is given twice under two names, each source's identity (the SHA-256 of its
model file or custom module, the sensor preset and overrides), the setup a resumed
study must match, and world seeds that overlap the training data's.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

from experiments.datagen.gen_data import TRAINING_SEEDS
from experiments.datagen.gen_targeted import TargetedConfig
from experiments.study.formats import upgrade_setup
from experiments.study.trial import policy_loader_for, trial_seed
from optigeo.atomic import file_sha256
from planners.depth_sources import ALIGNED_STUDENT, make_depth_source, parse_model_spec, source_identity
from worlds.registry import WORLDS

if TYPE_CHECKING:
    from experiments.study.runner import StudyConfig


def validate(cfg: StudyConfig, loader=None) -> dict:
    """Fail fast, before anything is created: unknown scenes, sources, sensor presets, a
    source given twice under two names, a missing policy (`loader`: a `ppo:` controller's
    policy loader, default the registered one). Returns the sources' identities."""
    for scene in cfg.scenes:
        if scene not in WORLDS:
            raise ValueError(f"unknown scene {scene!r}; expected one of {sorted(WORLDS)}")
    cfg.trial.sensor_config()
    seen: dict = {}
    for source in cfg.sources:
        m = parse_model_spec(source)
        # one model file aligned to the sensor (student-aligned:) and as is is two sources
        key = (m.kind, os.path.realpath(m.target) if m.kind in ("onnx", "checkpoint") else m.target,
               m.name == ALIGNED_STUDENT)
        if key in seen:
            raise ValueError(f"sources: {seen[key]!r} and {source!r} are the same source; give it once")
        seen[key] = source
        make_depth_source(source)
    if cfg.trial.policy_path is not None:
        if not os.path.isfile(cfg.trial.policy_path):
            raise ValueError(f"--controller {cfg.trial.controller}: no policy file {cfg.trial.policy_path!r}")
        policy_loader_for(cfg.trial, loader)(cfg.trial.policy_path)  # the rl extra is there and the policy loads
    return identities(cfg)


def identities(cfg: StudyConfig) -> dict:
    """source spec -> what its trials depend on besides the code (study_setup.json "sources")."""
    out = {}
    for source in cfg.sources:
        kind = parse_model_spec(source).kind
        if kind == "sensor":
            out[source] = {"kind": "sensor", "preset": cfg.trial.sensor,
                           "overrides": [list(kv) for kv in cfg.trial.sensor_overrides]}
        else:
            out[source] = source_identity(source) or {"kind": kind}
    if cfg.trial.policy_path is not None:
        out["controller"] = {"kind": "policy", "sha256": file_sha256(cfg.trial.policy_path)}
    return out


# The shipped student's training data: gen-data --frames 4000 at 8 views from seed 1,000,000
# (models/README.md), i.e. world seeds 1,000,000-1,000,499, from before gen-data's TRAINING_SEEDS.
SHIPPED_STUDENT_SEEDS = range(1_000_000, 1_000_500)


def training_seed_ranges() -> dict[str, range]:
    """Where training worlds come from: gen-data's TRAINING_SEEDS, the shipped student's
    data, and gen-targeted's default seeds (one world per scene from its base)."""
    base = TargetedConfig().seed
    return {"gen-data's training seeds": TRAINING_SEEDS,
            "the shipped student's training data": SHIPPED_STUDENT_SEEDS,
            "gen-targeted's default seeds": range(base, base + 1_000_000)}


def training_seed_overlap(cfg: StudyConfig) -> str | None:
    """A warning when the study's world seeds fall in a training seed range, else None."""
    lo, hi = trial_seed(cfg.seed, 0), trial_seed(cfg.seed, cfg.trials - 1)
    hits = [f"{name} {r.start}-{r.stop - 1}" for name, r in training_seed_ranges().items()
            if lo < r.stop and r.start <= hi]
    if not hits:
        return None
    return (f"warning: study world seeds {lo}-{hi} (--seed {cfg.seed}) overlap training worlds ({'; '.join(hits)}): "
            "a trained source may have seen them (the study's own seeds start at --seed 0)")


def trial_setup(cfg: StudyConfig, ids: dict) -> dict:
    """What every logged trial depends on besides its (scene, trial, source) key."""
    return json.loads(json.dumps({"seed": cfg.seed, "trial": asdict(cfg.trial), "sources": ids}))


def check_same_trials(cfg: StudyConfig, ids: dict, path: Path) -> None:
    """A resumed study must run its trials as the logged ones ran (more scenes, trials or
    sources are fine; a source whose model changed is not); otherwise the results
    would mix two setups."""
    if not path.exists():
        return  # a log from before the setup file existed: nothing to compare
    try:
        logged = upgrade_setup(json.loads(path.read_text()))
    except (json.JSONDecodeError, AttributeError, TypeError):
        raise ValueError(f"--resume: {path} is damaged; move the folder away to start over") from None
    now = trial_setup(cfg, ids)
    diff = [k for k in sorted(set(logged["trial"]) | set(now["trial"]))
            if logged["trial"].get(k) != now["trial"].get(k)]
    if logged["seed"] != now["seed"]:
        diff.insert(0, "seed")
    changed = [s for s in now["sources"] if s in logged["sources"] and logged["sources"][s] != now["sources"][s]]
    if diff:
        raise ValueError(f"--resume: {path.parent} was run with different settings ({', '.join(diff)}); "
                         "use the same options or another --out")
    if changed:
        raise ValueError(f"--resume: the model or module behind {changed} changed since {path.parent} was run "
                         f"(recorded in {path.name}); its trials would mix two models: use another --out")
