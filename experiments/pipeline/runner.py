"""Run a pipeline: every step not yet done, in order, each as `optigeo` commands in a
child process, then `pipeline.json` (config, commit, every step's commands, keys and
wall times) and `report.md` in the output folder.

A rerun skips finished steps (their `stage.json` carries the same key); an
interrupted step is rerun, and its commands resume (gen-data, gen-targeted and
rehab skip finished frames; training continues from its checkpoint).
Each step's output of its commands goes to `<step folder>/step.log`.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

from experiments.io import MARKER, claim_output_dir, clean_partial, create_output_dir
from experiments.pipeline.config import PipelineConfig
from experiments.pipeline.steps import DONE_FILE, TRAIN_CONFIG, Step, build_steps, commands
from experiments.study.runner import git_commit
from optigeo.atomic import atomic_write_bytes, atomic_write_json

COMMAND = "pipeline"
LOG_FILE = "step.log"
Runner = Callable[[list[str], Path], int]  # (argv after `optigeo`, log file) -> exit code


class StepFailed(ValueError):
    """A step's command exited non-zero (its log names the reason)."""


def run_child(argv: list[str], log: Path) -> int:
    """`optigeo *argv` in a child process (a fresh interpreter per command: MuJoCo's GL and
    torch never share one), its output appended to `log`."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    with open(log, "ab") as f:
        f.write(f"$ optigeo {shlex.join(argv)}\n".encode())
        f.flush()
        return subprocess.run([sys.executable, "-m", "experiments.cli", *argv], stdout=f, stderr=subprocess.STDOUT,
                              env=env).returncode


def _run_step(step: Step, runner: Runner, git: str, say: Callable[[str], None]) -> dict:
    step.folder.mkdir(parents=True, exist_ok=True)
    if step.train is not None:
        atomic_write_json(step.folder / TRAIN_CONFIG, step.train)
    argvs = commands(step)
    t0 = time.perf_counter()
    for argv in argvs:
        say(f"step {step.name}: optigeo {shlex.join(argv)}")
        code = runner(argv, step.folder / LOG_FILE)
        if code != 0:
            raise StepFailed(f"step {step.name}: `optigeo {shlex.join(argv)}` exited {code}; "
                             f"see {step.folder / LOG_FILE}")
    record = {"name": step.name, "stage": step.stage, "key": step.key, "params": step.params,
              "inputs": step.deps, "folder": str(step.folder),
              "commands": [f"optigeo {shlex.join(a)}" for a in argvs], "wall_s": round(time.perf_counter() - t0, 1),
              "git": git, "finished": time.strftime("%Y-%m-%dT%H:%M:%S")}
    atomic_write_json(step.folder / DONE_FILE, record)
    return record


def run_pipeline(cfg: PipelineConfig, runner: Runner = run_child, say: Callable[[str], None] = print) -> dict:
    """Run (or finish) `cfg`; return the pipeline.json content.

    Raises:
        ValueError: the output folder is not the pipeline's (experiments.io), or a step failed.
    """
    out = claim_output_dir(cfg.out, COMMAND, resume=True)
    steps = build_steps(cfg, out)
    create_output_dir(out, COMMAND)
    clean_partial(out, ("pipeline.json", "report.md", MARKER))
    git = git_commit()
    t0 = time.perf_counter()
    records = []
    for step in steps:
        done = step.done()
        if done is not None:
            say(f"step {step.name}: cached ({step.folder.name})")
            records.append({**done, "status": "cached"})
            continue
        records.append({**_run_step(step, runner, git, say), "status": "ran"})
    result = {"name": cfg.name, "config": cfg.source, "git": git, "wall_s": round(time.perf_counter() - t0, 1),
              "steps": records}
    atomic_write_json(out / "pipeline.json", result)
    atomic_write_bytes(out / "report.md", report(result, {s.name: s for s in steps}).encode())
    return result


def _fmt(v, spec: str = ".4f") -> str:
    return "-" if v is None else format(v, spec)


def report(result: dict, steps: dict[str, Step]) -> str:
    """report.md: the steps with their wall times, the rehab label quality, the eval tables."""
    lines = [f"# Pipeline `{result['name']}`", "", f"Commit `{result['git']}`; this run {result['wall_s']} s.", "",
             "| step | status | wall (s) | key |", "|---|---|---:|---|"]
    lines += [f"| {r['name']} | {r['status']} | {r['wall_s']} | `{r['key'][:12]}` |" for r in result["steps"]]
    quality_path = steps["rehab"].folder / "data" / "label_quality.json"
    if quality_path.is_file():
        q = json.loads(quality_path.read_text())
        lines += ["", f"## Label quality (rehab, tau = {q['tau']}), against the clean truth", ""]
        if q["quality"] is None:
            lines.append("No frame carries a clean truth.")
        else:
            lines += ["| label | region | coverage | AbsRel | d1.05 |", "|---|---|---:|---:|---:|"]
            for label in ("sensor", "rehabilitated"):
                for region, row in q["quality"][label].items():
                    lines.append(f"| {label} | {region} | {_fmt(row['coverage'], '.3f')} | {_fmt(row['abs_rel'])} "
                                 f"| {_fmt(row['delta_1.05'], '.3f')} |")
    ev = steps["eval"]
    lines += ["", "## Held-out evaluation (`optigeo eval`)", "",
              "| split | model | region | frames | coverage | AbsRel | d1.05 | d1.25 |",
              "|---|---|---|---:|---:|---:|---:|---:|"]
    notes: list[str] = []
    for s in ev.params["splits"]:
        for m in ev.params["models"]:
            path = ev.folder / f"{s}__{m}.json"
            if not path.is_file():
                continue
            res = json.loads(path.read_text())
            errors = [f["error"] for f in res["frames"].values() if "error" in f]
            if errors:
                notes.append(f"{s} / {m}: {len(errors)} of {len(res['frames'])} frames not scored ({errors[0]})")
            for region, row in res["summary"].items():
                lines.append(f"| {s} | {m} | {region} | {row.get('frames', 0)} | {_fmt(row.get('coverage'), '.3f')} "
                             f"| {_fmt(row.get('abs_rel'))} | {_fmt(row.get('delta_1.05'), '.3f')} "
                             f"| {_fmt(row.get('delta_1.25'), '.3f')} |")
    lines += [""] + [f"- {n}" for n in notes] if notes else []
    return "\n".join(lines) + "\n"
