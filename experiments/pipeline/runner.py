"""Run a pipeline: every step not yet done, in order, each as `optigeo` commands in a
child process, then `pipeline.json` (config, commit, every step's commands, keys and
wall times) and `report.md` in the output folder.

A rerun skips finished steps (their `stage.json` carries the same key); an
interrupted step is rerun, and its commands resume (gen-data, gen-targeted and
rehab skip finished frames; training continues from its checkpoint).
Each step's output of its commands goes to `<step folder>/step.log`.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

from experiments.io import MARKER, claim_output_dir, clean_partial, create_output_dir
from experiments.pipeline.card import write_card
from experiments.pipeline.config import PipelineConfig
from experiments.pipeline.report import TAU_PLOT, report
from experiments.pipeline.steps import DONE_FILE, TRAIN_CONFIG, Step, build_steps, commands, shipped
from experiments.study.runner import git_commit
from optigeo.atomic import atomic_write_bytes, atomic_write_json

COMMAND = "pipeline"
LOG_FILE = "step.log"
LOCK_FILE = ".step.lock"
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


@contextlib.contextmanager
def _step_lock(step: Step, say: Callable[[str], None]):
    """Hold the step's lock file: a second pipeline process (--only) waits for the first to
    finish a step instead of training into the same folder."""
    step.folder.mkdir(parents=True, exist_ok=True)
    with open(step.folder / LOCK_FILE, "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            say(f"step {step.name}: another pipeline process is running it; waiting")
            fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _selected(by_name: dict[str, Step], only: set[str] | None) -> list[Step]:
    if only is None:
        return list(by_name.values())
    unknown = sorted(only - set(by_name))
    if unknown:
        raise ValueError(f"--only: no step named {', '.join(unknown)}; the steps are {', '.join(by_name)}")
    selected = [s for s in by_name.values() if s.name in only]
    for step in selected:
        missing = [d for d in step.deps if d not in only and by_name[d].done() is None]
        if missing:
            raise ValueError(f"--only: step {step.name} needs {', '.join(missing)}, not done yet (run it first, "
                             "or add it to --only)")
    return selected


def run_pipeline(cfg: PipelineConfig, runner: Runner = run_child, say: Callable[[str], None] = print,
                 only: set[str] | None = None) -> dict:
    """Run (or finish) `cfg`; return the pipeline.json content.

    `only`: run just these steps (each one's inputs must be done, or be earlier in `only`),
    e.g. an ablation student in a second process beside the main run; such a partial run
    writes its steps' stage.json only, and the full run writes pipeline.json and report.md.

    Raises:
        ValueError: the output folder is not the pipeline's (experiments.io), an `only` step
            is unknown or its inputs are not done, or a step failed.
    """
    out = claim_output_dir(cfg.out, COMMAND, resume=True)
    by_name = {s.name: s for s in build_steps(cfg, out)}
    selected = _selected(by_name, only)
    create_output_dir(out, COMMAND)
    if only is None:
        clean_partial(out, ("pipeline.json", "report.md", TAU_PLOT, MARKER))
    git = git_commit()
    t0 = time.perf_counter()
    records = []
    for step in selected:
        with _step_lock(step, say):
            done = step.done()
            if done is not None:
                say(f"step {step.name}: cached ({step.folder.name})")
                records.append({**done, "status": "cached"})
                continue
            records.append({**_run_step(step, runner, git, say), "status": "ran"})
    result = {"name": cfg.name, "config": cfg.source, "git": git, "wall_s": round(time.perf_counter() - t0, 1),
              "steps": records}
    if only is not None:
        return result
    write_card(cfg, by_name, {r["name"]: r for r in records}, _command(cfg))
    atomic_write_json(out / "pipeline.json", result)
    atomic_write_bytes(out / "report.md", report(result, by_name, cfg, out).encode())
    return result


def _command(cfg: PipelineConfig) -> str:
    return f"optigeo pipeline --config {cfg.path}" if cfg.path else f"optigeo pipeline (config {cfg.name})"


def write_progress_report(cfg: PipelineConfig) -> tuple[Path, int, int]:
    """report.md (and tau.png) of the steps done so far, running nothing: a run that spans
    days can be read, and quoted, while it goes on. The next full run replaces it. The
    model card is written too once the shipped model is evaluated (it reads only that
    model's steps, not the ablations). Returns (report path, steps done, steps in the config)."""
    out = claim_output_dir(cfg.out, COMMAND, resume=True)
    by_name = {s.name: s for s in build_steps(cfg, out)}
    records = []
    for step in by_name.values():
        done = step.done()
        records.append({**done, "status": "done"} if done is not None else
                       {"name": step.name, "status": "not run", "wall_s": "-", "key": step.key})
    finished = [r for r in records if r["status"] == "done"]
    result = {"name": cfg.name, "config": cfg.source, "git": git_commit(), "steps": records,
              "progress": True, "partial": len(finished) < len(records)}
    if {s.name for s in shipped(by_name)} <= {r["name"] for r in finished}:
        write_card(cfg, by_name, {r["name"]: r for r in finished}, _command(cfg))
    path = out / "report.md"
    atomic_write_bytes(path, report(result, by_name, cfg, out).encode())
    return path, len(finished), len(records)
