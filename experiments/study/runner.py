"""The repeated-trial study: scenes x trials x depth sources, resumable, in processes."""

from __future__ import annotations

import json
import os
import subprocess
from dataclasses import asdict, dataclass, field
from pathlib import Path

from experiments.io import atomic_write_bytes, atomic_write_json, ensure_writable_dir
from experiments.study.stats import summarise
from experiments.study.trial import TrialConfig, run_trial
from worlds import STUDY_WORLDS

RESULT_KEYS = ("scene", "trial", "source", "seed", "outcome", "collided_with", "collided_class",
               "path_length", "shortest_path", "time_s", "spl", "detail")


@dataclass(frozen=True)
class StudyConfig:
    """A study. `sources` are depth-source specs (sensor, oracle, student[:PATH], custom:...)."""

    scenes: tuple[str, ...] = STUDY_WORLDS
    trials: int = 20
    sources: tuple[str, ...] = ("sensor", "oracle")
    seed: int = 0
    workers: int = 1
    video: bool = False
    trial: TrialConfig = field(default_factory=TrialConfig)

    def __post_init__(self):
        if not 1 <= self.trials <= 10_000:
            raise ValueError(f"trials={self.trials!r} out of range 1..10000")
        if not 1 <= self.workers <= 64:
            raise ValueError(f"workers={self.workers!r} out of range 1..64")
        if not self.scenes or not self.sources:
            raise ValueError("a study needs at least one scene and one source")
        if self.seed < 0:
            raise ValueError(f"seed={self.seed!r} must be >= 0")

    def jobs(self) -> list[tuple[str, int, str]]:
        return [(scene, i, source) for scene in self.scenes for i in range(self.trials) for source in self.sources]


def validate(cfg: StudyConfig) -> None:
    """Fail fast, before any trial runs: unknown scenes, sources or sensor presets."""
    from planners.depth_sources import make_depth_source
    from worlds.registry import WORLDS

    for scene in cfg.scenes:
        if scene not in WORLDS:
            raise ValueError(f"unknown scene {scene!r}; expected one of {sorted(WORLDS)}")
    cfg.trial.sensor_config()
    for source in cfg.sources:
        make_depth_source(source)


def _job(args) -> dict:
    scene, trial, source, cfg, video_dir = args
    video = None
    if video_dir:
        video = str(Path(video_dir) / f"{scene}-{trial:03d}-{source.replace(':', '_').replace('/', '_')}.mp4")
    return run_trial(scene, trial, source, cfg.trial, cfg.seed, video).to_dict()


def read_log(path: Path) -> list[dict]:
    """Finished trials from trials.jsonl; a torn last line (killed mid-write) is ignored."""
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


def run_study(cfg: StudyConfig, out: str | Path, resume: bool = False, progress: bool = True,
              ray_address: str | None = None) -> dict:
    """Run (or resume) a study into `out`; return results.json's content.

    Trials run in `cfg.workers` processes, or as Ray tasks on the cluster at
    `ray_address` (same results: every trial depends only on its own seed).
    """
    validate(cfg)  # before anything is created in `out`
    out = ensure_writable_dir(out)
    log_path = out / "trials.jsonl"
    done = {}
    if resume:
        _check_same_trials(cfg, out / _SETUP_FILE)
        for row in read_log(log_path):
            done[(row["scene"], row["trial"], row["source"])] = row
    elif log_path.exists() and log_path.stat().st_size:
        raise FileExistsError(f"{log_path} exists; pass --resume to continue it or choose another --out")
    atomic_write_json(out / _SETUP_FILE, _trial_setup(cfg))
    _rewrite_log(log_path, list(done.values()))
    video_dir = None
    if cfg.video:
        video_dir = out / "videos"
        video_dir.mkdir(exist_ok=True)
    todo = [(s, i, src, cfg, video_dir) for (s, i, src) in cfg.jobs() if (s, i, src) not in done]
    _run_jobs(todo, cfg.workers, log_path, done, progress, total=len(cfg.jobs()), ray_address=ray_address,
              commit=_git_commit())
    results = _results(cfg, [done[k] for k in cfg.jobs()])
    atomic_write_json(out / "results.json", results)
    from experiments.study.report import write_report

    write_report(out, results, [done[k] for k in cfg.jobs()], cfg)
    return results


_SETUP_FILE = "study_setup.json"


def _trial_setup(cfg: StudyConfig) -> dict:
    """What every logged trial depends on besides its (scene, trial, source) key."""
    return json.loads(json.dumps({"seed": cfg.seed, "trial": asdict(cfg.trial)}))


def _check_same_trials(cfg: StudyConfig, path: Path) -> None:
    """A resumed study must run its trials as the logged ones ran (more scenes,
    trials or sources are fine); otherwise the results would mix two setups."""
    if not path.exists():
        return  # a log from before the setup file existed: nothing to compare
    logged, now = json.loads(path.read_text()), _trial_setup(cfg)
    if logged != now:
        diff = [k for k in sorted(set(logged["trial"]) | set(now["trial"]))
                if logged["trial"].get(k) != now["trial"].get(k)]
        if logged["seed"] != now["seed"]:
            diff.insert(0, "seed")
        raise ValueError(f"--resume: {path.parent} was run with different settings ({', '.join(diff)}); "
                         "use the same options or another --out")


def _rewrite_log(path: Path, rows: list[dict]) -> None:
    atomic_write_bytes(path, "".join(json.dumps(r, sort_keys=True) + "\n" for r in rows).encode())


def _append(path: Path, row: dict) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(row, sort_keys=True) + "\n")
        f.flush()
        os.fsync(f.fileno())


def _ray_results(todo, address: str):
    """Yield trial rows as Ray tasks finish (ray is an optional extra)."""
    try:
        import ray
    except ImportError:
        raise ValueError("--ray needs the ray extra: pip install -e '.[ray]'") from None
    connected_here = not ray.is_initialized()
    if connected_here:
        ray.init(address=address, log_to_driver=False)
    try:
        task = ray.remote(_job)
        pending = [task.remote(job) for job in todo]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            yield ray.get(ready[0])
    finally:
        if connected_here:
            # A driver left connected is killed when its cluster stops (`ray stop`).
            ray.shutdown()


def _run_jobs(todo, workers, log_path, done, progress, total, ray_address=None, commit="unknown") -> None:
    from tqdm import tqdm

    bar = tqdm(total=total, initial=total - len(todo), desc="trials", unit="trial", disable=not progress)
    try:
        pool = None
        if ray_address:
            results = _ray_results(todo, ray_address)
        elif workers == 1 or len(todo) <= 1:
            results = map(_job, todo)
        else:
            import multiprocessing as mp

            pool = mp.get_context("spawn").Pool(workers, maxtasksperchild=20)
            results = pool.imap_unordered(_job, todo)
        try:
            for row in results:
                row["git"] = commit  # a resumed study may mix commits; results.json lists them
                _append(log_path, row)
                done[(row["scene"], row["trial"], row["source"])] = row
                bar.set_postfix_str(f"{row['scene']}/{row['source']}: {row['outcome']}")
                bar.update()
        finally:
            if pool is not None:
                pool.terminate()
                pool.join()
    finally:
        bar.close()


def _git_commit() -> str:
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
    config.pop("workers")  # how the work was spread does not change the results
    return {"config": config, "git": _git_commit(),
            "trial_git": sorted({r.get("git", "unknown") for r in rows}),
            "sources": summarise(trials, list(cfg.sources), list(cfg.scenes)), "trials": trials}
