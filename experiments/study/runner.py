"""The repeated-trial study: scenes x trials x depth sources, resumable, in processes.

Honest by construction: duplicate scenes or sources are refused (they would count
one trial several times); each source's identity (the model file's or custom
module's SHA-256, the sensor preset and overrides) is recorded in
study_setup.json and `resume` refuses a changed one; errored trials are retried
on resume and left out of the statistics; every trial has a wall-clock limit.
"""

from __future__ import annotations

import json
import os
import subprocess
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

from tqdm import tqdm

from experiments.io import claim_output_dir, clean_partial, create_output_dir, remove_outputs
from experiments.study.formats import RESULTS_FORMAT, check_row, upgrade_row
from experiments.study.report import write_report
from experiments.study.setup import check_same_trials, training_seed_overlap, trial_setup, validate
from experiments.study.stats import summarise
from experiments.study.trial import TrialConfig, error_record, policy_loader_for, run_trial
from experiments.study.workers import DEFAULT_TRIAL_TIMEOUT, run_stoppable
from optigeo.atomic import atomic_write_bytes, atomic_write_json
from worlds import STUDY_WORLDS

RESULT_KEYS = ("scene", "trial", "source", "seed", "outcome", "collided_with", "collided_class",
               "path_length", "shortest_path", "time_s", "spl", "detail")
SETUP_FILE = "study_setup.json"
# What a study writes in its folder (--force removes these and nothing else)
STUDY_OUTPUTS = ("trials.jsonl", SETUP_FILE, "results.json", "report.md", "success.png", "map_*.png", "videos")


@dataclass(frozen=True)
class StudyConfig:
    """A study. `sources` are depth-source specs (sensor, oracle, student[:PATH], custom:...).

    trial_timeout: wall-clock seconds a trial may take before it is stopped and filed
    as an error (how the work is run, like `workers`: not part of the results).
    """

    scenes: tuple[str, ...] = STUDY_WORLDS
    trials: int = 20
    sources: tuple[str, ...] = ("sensor", "oracle")
    seed: int = 0
    workers: int = 1
    video: bool = False
    trial: TrialConfig = field(default_factory=TrialConfig)
    trial_timeout: float = DEFAULT_TRIAL_TIMEOUT

    def __post_init__(self):
        if not 1 <= self.trials <= 10_000:
            raise ValueError(f"trials={self.trials!r} out of range 1..10000")
        if not 1 <= self.workers <= 64:
            raise ValueError(f"workers={self.workers!r} out of range 1..64")
        if not self.scenes or not self.sources:
            raise ValueError("a study needs at least one scene and one source")
        if self.seed < 0:
            raise ValueError(f"seed={self.seed!r} must be >= 0")
        if not 1.0 <= self.trial_timeout <= 86_400.0:
            raise ValueError(f"trial_timeout={self.trial_timeout!r} out of range 1..86400 s")
        for name, items in (("scenes", self.scenes), ("sources", self.sources)):
            twice = sorted({x for x in items if items.count(x) > 1})
            if twice:
                raise ValueError(f"{name}: {twice} given more than once; each would count the same trials again")

    def jobs(self) -> list[tuple[str, int, str]]:
        return [(scene, i, source) for scene in self.scenes for i in range(self.trials) for source in self.sources]


def _job(args) -> dict:
    """One trial in a worker. `loader` (a `ppo:` policy loader or None) travels as a reference
    to its function, so unpickling it imports the module that provides it."""
    scene, trial, source, cfg, video_dir, loader = args
    video = None
    if video_dir:
        video = str(Path(video_dir) / f"{scene}-{trial:03d}-{source.replace(':', '_').replace('/', '_')}.mp4")
    return run_trial(scene, trial, source, cfg.trial, cfg.seed, video, policy_loader=loader).to_dict()


def _failed(args, reason: str) -> dict:
    scene, trial, source, cfg, _, _ = args
    return error_record(scene, trial, source, cfg.seed, f"trial stopped: {reason}").to_dict()


def read_log(path: Path) -> list[dict]:
    """Finished trials from trials.jsonl (upgraded to the current format); a torn last line
    (killed mid-write) is ignored. ValueError naming the file and line for any other bad line."""
    if not path.exists():
        return []
    lines = path.read_text().splitlines()
    rows = []
    for i, line in enumerate(lines, 1):
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            if i == len(lines):
                continue  # the torn last line of a killed run
            raise ValueError(f"{path}:{i}: not valid JSON; the log is damaged (move it away to start over)") from None
        rows.append(upgrade_row(check_row(row, f"{path}:{i}")))
    return rows


def _is_old_study(path: Path) -> bool:
    """An unmarked folder holding only a study's own files (a study from before markers)."""
    return (path / "trials.jsonl").is_file() and all(
        any(Path(e).match(p) for p in STUDY_OUTPUTS) for e in os.listdir(path))


def run_study(cfg: StudyConfig, out: str | Path, resume: bool = False, progress: bool = True,
              ray_address: str | None = None, force: bool = False, command: str = "study",
              warn: Callable[[str], None] | None = None, policy_loader: Callable | None = None) -> dict:
    """Run (or resume) a study into `out`; return results.json's content.

    Trials run in `cfg.workers` processes, or as Ray tasks on the cluster at
    `ray_address` (same results: every trial depends only on its own seed). `out`
    must be new, empty, or an earlier output of `command` (`resume` continues it,
    `force` starts over, deleting only the study's own files). `warn(message)` hears
    of a doubtful but valid setup (seeds that overlap the training data's) once every
    input has been checked. `policy_loader` loads a `ppo:PATH` controller's policy
    (default: the one registered in experiments.study.trial.POLICY_LOADERS).
    """
    out = claim_output_dir(out, command, force=force, resume=resume, resumable=True,
                           adopt=_is_old_study if resume or force else None)
    ids = validate(cfg, policy_loader)  # before anything is created in `out`
    loader = policy_loader_for(cfg.trial, policy_loader)
    if ray_address:
        _ray()
    log_path = out / "trials.jsonl"
    done = {}
    warning = training_seed_overlap(cfg)
    if warning and warn is not None:
        warn(warning)
    if resume:
        check_same_trials(cfg, ids, out / SETUP_FILE)
        for row in read_log(log_path):
            if row["outcome"] != "error":  # errored trials run again
                done[(row["scene"], row["trial"], row["source"])] = row
    create_output_dir(out, command)
    if force:
        remove_outputs(out, STUDY_OUTPUTS)
    clean_partial(out, STUDY_OUTPUTS)
    atomic_write_json(out / SETUP_FILE, trial_setup(cfg, ids))
    _rewrite_log(log_path, list(done.values()))
    video_dir = None
    if cfg.video:
        video_dir = out / "videos"
        video_dir.mkdir(exist_ok=True)
    todo = [(s, i, src, cfg, video_dir, loader) for (s, i, src) in cfg.jobs() if (s, i, src) not in done]
    _run_jobs(todo, cfg, log_path, done, progress, total=len(cfg.jobs()), ray_address=ray_address,
              commit=git_commit())
    rows = [done[k] for k in cfg.jobs()]
    results = _results(cfg, rows)
    atomic_write_json(out / "results.json", results)
    write_report(out, results, rows, cfg)
    return results


def _rewrite_log(path: Path, rows: list[dict]) -> None:
    atomic_write_bytes(path, "".join(json.dumps(r, sort_keys=True) + "\n" for r in rows).encode())


def _append(path: Path, row: dict) -> None:
    """One row at the end of the log (a torn last line from a kill or a full disk is skipped
    by read_log). Raises OSError naming the file."""
    try:
        with open(path, "a") as f:
            f.write(json.dumps(row, sort_keys=True) + "\n")
            f.flush()
            os.fsync(f.fileno())
    except OSError as exc:
        if exc.errno is None:
            raise
        raise OSError(exc.errno, f"cannot write {path}: {exc.strerror}", str(path)) from None


def _ray():
    try:
        import ray
    except ImportError:
        raise ValueError("--ray needs the ray extra: pip install -e '.[ray]'") from None
    return ray


def _job_stoppable(job) -> dict:
    """One trial in its own stoppable process (what a Ray task runs)."""
    return next(run_stoppable([job], _job, 1, job[3].trial_timeout, _failed))


def _ray_results(todo, address: str):
    """Yield trial rows as Ray tasks finish (ray is an optional extra)."""
    ray = _ray()
    connected_here = not ray.is_initialized()
    if connected_here:
        ray.init(address=address, log_to_driver=False)
    pending = []
    try:
        task = ray.remote(_job_stoppable)
        pending = [task.remote(job) for job in todo]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            yield ray.get(ready[0])
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        if connected_here:
            # A driver left connected is killed when its cluster stops (`ray stop`).
            ray.shutdown()


def _run_jobs(todo, cfg: StudyConfig, log_path, done, progress, total, ray_address=None, commit="unknown") -> None:
    bar = tqdm(total=total, initial=total - len(todo), desc="trials", unit="trial", disable=not progress)
    if ray_address:
        results = _ray_results(todo, ray_address)
    else:
        results = run_stoppable(todo, _job, cfg.workers, cfg.trial_timeout, _failed)
    try:
        for row in results:
            row["git"] = commit  # a resumed study may mix commits; results.json lists them
            _append(log_path, row)
            done[(row["scene"], row["trial"], row["source"])] = row
            bar.set_postfix_str(f"{row['scene']}/{row['source']}: {row['outcome']}")
            bar.update()
    finally:
        results.close()  # stops the workers, also on Ctrl-C
        bar.close()


def git_commit() -> str:
    """HEAD's commit, with "+dirty" when tracked files differ from it (the trials ran uncommitted code)."""
    here = Path(__file__).parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                              cwd=here).stdout.strip()
        if not head:
            return "unknown"
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--"], capture_output=True, timeout=10,
                               cwd=here).returncode == 1
        return head + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _results(cfg: StudyConfig, rows: list[dict]) -> dict:
    trials = [{k: r[k] for k in RESULT_KEYS} for r in rows]
    config = asdict(cfg)
    for how in ("workers", "trial_timeout"):  # how the work was run does not change the results
        config.pop(how)
    warning = training_seed_overlap(cfg)
    return {"format": RESULTS_FORMAT, "config": config, "git": git_commit(),
            "trial_git": sorted({r.get("git", "unknown") for r in rows}),
            "errors": sum(r["outcome"] == "error" for r in rows),
            "warnings": [warning] if warning else [],
            "sources": summarise(trials, list(cfg.sources), list(cfg.scenes)), "trials": trials}
