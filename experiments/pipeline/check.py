"""`optigeo pipeline --config C --check-training OUT`: build every training stage of a
config (its model, augmentation, losses and DDP ranks) and run one optimizer step of
each on a tiny generated dataset, without generating the config's data.

It is how a paper-scale config (ViT-H+ teacher, ViT-S student, torchrun DDP) meant for
a GPU cluster is checked on a small machine: the models are built at full size, the
steps run at the config's token budget with one sample per rank. `--check-procs` caps
the ranks (memory: a ViT-H+ rank with AdamW holds ~14 GB) and `--check-stages` picks
the stages, so a small machine can check the teacher on one rank and the student on two.
"""

from __future__ import annotations

import resource
import shlex
import time
from pathlib import Path
from typing import Callable

from experiments.io import claim_output_dir, create_output_dir
from experiments.pipeline.config import PipelineConfig
from experiments.pipeline.report import read_losses
from optigeo.atomic import atomic_write_json

COMMAND = "pipeline-check"
TINY_DATA = ["gen-data", "--frames", "2", "--views-per-world", "2", "--worlds", "glass_door", "--size", "96x64",
             "--label", "sensor", "--seed", "1000000000"]
Runner = Callable[[list[str], Path], int]
STAGES = ("teacher", "student")


def check_training(cfg: PipelineConfig, out: str | Path, runner: Runner, procs: int = 2,
                   say: Callable[[str], None] = print, stages: tuple[str, ...] = STAGES) -> dict:
    """Run one step of each of `stages` (the teacher, the student) of `cfg` in `out`; return
    (and write `check-<stages>.json`) each stage's command, ranks, wall time and exit code.

    Raises:
        ValueError: `out` is not this command's, or a step failed (its log is named).
    """
    if procs < 1:
        raise ValueError(f"--check-procs={procs}: expected >= 1")
    if cfg.parent is not None:
        raise ValueError("--check-training: this config fine-tunes a parent file; it has no teacher or student")
    if not stages or set(stages) - set(STAGES):
        raise ValueError(f"--check-stages={','.join(stages)}: expected some of {','.join(STAGES)}")
    out = claim_output_dir(out, COMMAND, resume=True)
    create_output_dir(out, COMMAND)
    data = out / "data"
    log = out / "check.log"
    if not (data / "index.txt").is_file():
        if runner([*TINY_DATA[:1], "--out", str(data), *TINY_DATA[1:]], log) != 0:
            raise ValueError(f"tiny dataset: gen-data failed; see {log}")
    specs = {"teacher": cfg.teacher, "student": cfg.student}
    done = []
    for name in (n for n in STAGES if n in stages):
        spec = specs[name]
        ranks = min(cfg.nproc_per_node, procs)
        train = {**spec.train, "data": [str(data)], "data_weights": None, "out": str(out / name), "steps": 1,
                 "batch_size": 1, "num_workers": 0, "threads": 1, "ckpt_every": 1, "log_every": 1, "device": "cpu"}
        path = out / f"{name}_config.json"
        atomic_write_json(path, train)
        argv = ["train", "--config", str(path), "--force", "--nproc-per-node", str(ranks)]
        say(f"{name}: {spec.train['model']}, {ranks} rank(s) (config: {cfg.nproc_per_node}): optigeo {shlex.join(argv)}")
        t0 = time.perf_counter()
        code = runner(argv, log)
        done.append({"stage": name, "model": spec.train["model"], "ranks": ranks,
                     "config_ranks": cfg.nproc_per_node, "command": f"optigeo {shlex.join(argv)}",
                     "wall_s": round(time.perf_counter() - t0, 1), "exit": code,
                     "loss": _first_loss(out / name / "losses.jsonl")})
        if code != 0:
            raise ValueError(f"{name}: one training step failed (exit {code}); see {log}")
    # ru_maxrss of the children: the largest rank's peak, in KiB on Linux
    result = {"config": cfg.name, "stages": done,
              "peak_rss_gib": round(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 2**20, 2)}
    atomic_write_json(out / f"check-{'-'.join(stages)}.json", result)
    return result


def _first_loss(path: Path) -> float | None:
    rows = read_losses(path)
    return rows[0].get("loss") if rows else None
