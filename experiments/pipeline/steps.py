"""The pipeline's steps: data -> teacher -> rehab -> student -> export -> eval.

A step is a name, its parameters, the steps it reads, and the `optigeo` commands
that make its outputs inside its folder (a dataset in `data/`, a training run in
`run/`; the step's `step.log` and `stage.json` beside them). Its key is the SHA-256 of its parameters and of its
inputs' keys, so a changed dataset changes every step downstream of it, and
nothing else. The folder is `<out>/<name>-<key[:12]>`; `stage.json` written
there last marks the step done. Code changes do not change keys: delete a
step's folder to redo it.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from experiments.pipeline.config import REHAB_NAME, PipelineConfig, TrainSpec, flag_args

DONE_FILE = "stage.json"
RUN_DIR = "run"  # a training step's TrainConfig.out inside its folder
DATA_DIR = "data"  # a data or rehab step's dataset inside its folder
TRAIN_CONFIG = "train_config.json"


@dataclass
class Step:
    """One cached unit of work. `commands(folder)` gives the argv lists (after `optigeo`)."""

    name: str
    stage: str
    params: dict
    deps: list[str]
    key: str = ""
    folder: Path = field(default_factory=Path)
    train: dict | None = None  # TrainConfig fields written to TRAIN_CONFIG before the commands
    argv: list[list[str]] = field(default_factory=list)

    def done(self) -> dict | None:
        path = self.folder / DONE_FILE
        if not path.is_file():
            return None
        record = json.loads(path.read_text())
        return record if record.get("key") == self.key else None


def _key(name: str, params: dict, dep_keys: list[str]) -> str:
    text = json.dumps({"step": name, "params": params, "inputs": dep_keys}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _data_name(name: str) -> str:
    return f"data-{name}"


def build_steps(cfg: PipelineConfig, out: Path) -> list[Step]:
    """Every step of `cfg` in run order, keyed and placed under `out` (nothing is created)."""
    steps: dict[str, Step] = {}

    def add(step: Step) -> Step:
        step.key = _key(step.name, step.params, [steps[d].key for d in step.deps])
        step.folder = out / f"{step.name}-{step.key[:12]}"
        steps[step.name] = step
        return step

    for name, spec in cfg.data.items():
        add(Step(_data_name(name), "data", {"command": spec["command"], "args": spec.get("args", {})}, []))

    def dataset_folder(name: str) -> str:
        return str(steps["rehab" if name == REHAB_NAME else _data_name(name)].folder / DATA_DIR)

    def train_step(name: str, spec: TrainSpec, deps: list[str]) -> Step:
        step = add(Step(name, name, {"train": spec.train, "data": list(spec.data),
                                     "data_weights": spec.data_weights}, deps))
        step.train = spec.config([dataset_folder(n) for n in spec.data], str(step.folder / RUN_DIR))
        return step

    def data_deps(names) -> list[str]:
        return ["rehab" if n == REHAB_NAME else _data_name(n) for n in names]

    teacher = train_step("teacher", cfg.teacher, data_deps(cfg.teacher.data))
    teacher_ckpt = str(teacher.folder / RUN_DIR / "last.pt")
    real = _data_name(cfg.rehab["data"])
    rehab_args = {k: v for k, v in cfg.rehab.items() if k != "data"}
    rehab = add(Step("rehab", "rehab", {"args": rehab_args}, ["teacher", real]))
    rehab.argv = [["rehab", "--teacher", teacher_ckpt, "--data", dataset_folder(cfg.rehab["data"]),
                   "--out", dataset_folder(REHAB_NAME), *flag_args({"threads": cfg.threads, **rehab_args})]]
    student = train_step("student", cfg.student, data_deps(cfg.student.data))
    export = add(Step("export", "export", {"args": cfg.export}, ["student"]))
    onnx = str(export.folder / "student.onnx")
    export.argv = [["export", str(student.folder / RUN_DIR / "last.pt"), "--out", onnx, "--force",
                    *flag_args(cfg.export)]]
    models = {"student": onnx, "teacher": teacher_ckpt, "sensor": "sensor"}
    splits = [_data_name(s) for s in cfg.eval["splits"]]
    ev = add(Step("eval", "eval", dict(cfg.eval), ["export", "teacher", *splits]))
    ev.argv = [["eval", "--model", models[m], "--data", dataset_folder(s),
                "--json", str(ev.folder / f"{s}__{m}.json"), "--threads", str(cfg.threads), "--force",
                *flag_args(cfg.eval["args"])]
               for s in cfg.eval["splits"] for m in cfg.eval["models"]]
    for name, spec in cfg.data.items():
        step = steps[_data_name(name)]
        step.argv = [[spec["command"], "--out", str(step.folder / DATA_DIR), *flag_args(spec.get("args", {}))]]
    return list(steps.values())


def commands(step: Step) -> list[list[str]]:
    """The argv lists to run now: a training step resumes from its checkpoint when one exists."""
    if step.train is None:
        return step.argv
    argv = ["train", "--config", str(step.folder / TRAIN_CONFIG)]
    if (step.folder / RUN_DIR / "last.pt").is_file():
        argv.append("--resume")
    return [argv]
