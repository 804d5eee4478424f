"""The pipeline's steps: data -> teacher -> rehab -> student -> export -> eval, then
the ablations (rehab at another tau -> student -> eval), the label-quality rehabs and
the navigation check of every exported student. A config with a parent (a shipped
ONNX) has no teacher, rehab or student: its fine-tune stages start from the file.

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

from experiments.pipeline.config import MAIN_STUDENT, REHAB_NAME, PipelineConfig, TrainSpec, finetune_name, flag_args

DONE_FILE = "stage.json"
RUN_DIR = "run"  # a training step's TrainConfig.out inside its folder
DATA_DIR = "data"  # a data or rehab step's dataset inside its folder
TRAIN_CONFIG = "train_config.json"
METRIC_AS_IS = {"student-metric": {"align": "none"}}  # eval flags of the student's metric depth, not aligned
PARENT = "parent"  # the nav check's row of a config's parent file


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
    procs: int = 1  # a training step's DDP ranks (`optigeo train --nproc-per-node`)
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

    def dataset_folder(name: str, rehab: str = "rehab") -> str:
        return str(steps[rehab if name == REHAB_NAME else _data_name(name)].folder / DATA_DIR)

    def data_deps(names, rehab: str = "rehab") -> list[str]:
        return [rehab if n == REHAB_NAME else _data_name(n) for n in names]

    def train_step(name: str, spec: TrainSpec, rehab: str = "rehab", init: Step | None = None) -> Step:
        params = {"train": spec.train, "data": list(spec.data), "data_weights": spec.data_weights}
        if cfg.nproc_per_node > 1:  # DDP ranks change the effective batch, so they are part of the key
            params["nproc_per_node"] = cfg.nproc_per_node
        from_parent = init is None and cfg.parent is not None
        if from_parent:  # the file's digest, not its path, names the weights the stage starts from
            params["parent_sha256"] = cfg.parent["sha256"]
        deps = data_deps(spec.data, rehab) + ([] if init is None else [init.name])
        step = add(Step(name, "teacher" if name == "teacher" else "student", params, deps))
        step.procs = cfg.nproc_per_node
        step.train = spec.config([dataset_folder(n, rehab) for n in spec.data], str(step.folder / RUN_DIR))
        if init is not None:
            step.train["init"] = str(init.folder / RUN_DIR / "last.pt")
        elif from_parent:
            step.train["init"] = str(Path(cfg.parent["onnx"]).resolve())
        return step

    def rehab_step(name: str, data: str, tau: float | None) -> Step:
        args = {k: v for k, v in cfg.rehab.items() if k != "data"}
        args = args if tau is None else {**args, "tau": tau}
        step = add(Step(name, "rehab", {"args": args}, ["teacher", _data_name(data)]))
        step.argv = [["rehab", "--teacher", str(steps["teacher"].folder / RUN_DIR / "last.pt"),
                      "--data", dataset_folder(data), "--out", str(step.folder / DATA_DIR),
                      *flag_args({"threads": cfg.threads, **args})]]
        return step

    def export_step(name: str, trained: Step) -> str:
        step = add(Step(name, "export", {"args": cfg.export}, [trained.name]))
        onnx = str(step.folder / "student.onnx")
        step.argv = [["export", str(trained.folder / RUN_DIR / "last.pt"), "--out", onnx, "--force",
                      *flag_args(cfg.export)]]
        return onnx

    folders = {**{s: dataset_folder(s) for s in cfg.eval["splits"]},
               **{n: str(Path(f).resolve()) for n, f in cfg.eval.get("external", {}).items()}}

    def own_tokens(spec: TrainSpec) -> dict:
        """A checkpoint is evaluated at its training's token budget (when it set one)."""
        tokens = (spec.train.get("augment") or {}).get("tokens")
        return {} if tokens is None else {"tokens": tokens}

    def eval_step(name: str, models: dict[str, str], deps: list[str], own: dict[str, dict]) -> Step:
        params = {**cfg.eval, "models": list(models)}
        step = add(Step(name, "eval", params, [*deps, *(_data_name(s) for s in cfg.eval["splits"])]))
        step.argv = [["eval", "--model", model, "--data", folder,
                      "--json", str(step.folder / f"{s}__{m}.json"), "--threads", str(cfg.threads), "--force",
                      *flag_args({**cfg.eval["args"], **own.get(m, {})})]
                     for s, folder in folders.items() for m, model in models.items()]
        return step

    tuned_rehab, previous = "rehab", None
    if cfg.parent is None:
        teacher = train_step("teacher", cfg.teacher)
        rehab_step("rehab", cfg.rehab["data"], None)
        previous = train_step("student", cfg.student)
        onnx = export_step("export", previous)
        exported = {MAIN_STUDENT: ("export", onnx)}  # name -> (export step, ONNX), for the nav check
        models = {"student": onnx, "student-metric": onnx, "sensor": "sensor",
                  "teacher": str(teacher.folder / RUN_DIR / "last.pt")}
        eval_step("eval", {m: models[m] for m in cfg.eval["models"]}, ["export", "teacher"],
                  {**METRIC_AS_IS, "teacher": own_tokens(cfg.teacher)})
        if cfg.finetune_rehab is not None:
            tuned_rehab = rehab_step("rehab-finetune", cfg.finetune_rehab, None).name
    else:  # the eval's sensor rows are this run's; the parent is a row of the nav check
        if "sensor" in cfg.eval["models"]:
            eval_step("eval", {"sensor": "sensor"}, [], {})
        exported = {PARENT: (None, str(Path(cfg.parent["onnx"]).resolve()))}
    for i, spec in enumerate(cfg.finetune):
        name = finetune_name(i)
        previous = train_step(name, spec, tuned_rehab, init=previous)
        tuned = export_step(f"export-{name}", previous)
        exported[name] = (f"export-{name}", tuned)
        eval_step(f"eval-{name}", {m: tuned for m in cfg.eval["models"] if m in ("student", "student-metric")},
                  [f"export-{name}"], METRIC_AS_IS)
    for a in cfg.ablations:
        rehab_name = "rehab" if a.tau is None else f"rehab-tau{a.tau:g}"
        if rehab_name not in steps:
            rehab_step(rehab_name, cfg.rehab["data"], a.tau)
        # exported and evaluated as the pipeline's student is (and ready for the study)
        train_step(f"student-{a.name}", a.student, rehab_name)
        exported[a.name] = (f"export-{a.name}", export_step(f"export-{a.name}", steps[f"student-{a.name}"]))
        eval_step(f"eval-{a.name}", {"student": exported[a.name][1]}, [f"export-{a.name}"], {})
    if cfg.label_quality is not None:
        for tau in cfg.taus():
            rehab_step(f"quality-tau{tau:g}", cfg.label_quality, tau)
    if cfg.nav_check is not None:
        params = {"data": cfg.nav_check, "models": ["sensor", *exported],
                  **({} if cfg.parent is None else {"parent_sha256": cfg.parent["sha256"]})}
        nav = add(Step("nav-check", "eval", params,
                       [_data_name(cfg.nav_check), *(e for e, _ in exported.values() if e is not None)]))
        nav.argv = [["nav-check", "--model", model, "--data", dataset_folder(cfg.nav_check),
                     "--json", str(nav.folder / f"{name}.json"), "--threads", str(cfg.threads), "--force"]
                    for name, model in [("sensor", "sensor"), *((n, o) for n, (_, o) in exported.items())]]
    for name, spec in cfg.data.items():
        step = steps[_data_name(name)]
        step.argv = [[spec["command"], "--out", str(step.folder / DATA_DIR), *flag_args(spec.get("args", {}))]]
    return list(steps.values())


def finetune_steps(steps: dict[str, Step]) -> list[Step]:
    """The fine-tune stages' training steps, in chain order."""
    return [s for s in steps.values() if s.name.startswith("finetune") and s.train is not None]


def shipped(steps: dict[str, Step]) -> tuple[Step, Step, Step]:
    """(training, export, eval) steps of the model the card describes and --ship copies:
    the last fine-tune stage when the config has one, else the student."""
    tuned = finetune_steps(steps)
    name = tuned[-1].name if tuned else "student"
    tag = f"-{name}" if tuned else ""
    return steps[name], steps[f"export{tag}"], steps[f"eval{tag}"]


def commands(step: Step) -> list[list[str]]:
    """The argv lists to run now: a training step resumes from its checkpoint when one exists."""
    if step.train is None:
        return step.argv
    argv = ["train", "--config", str(step.folder / TRAIN_CONFIG)]
    if step.procs > 1:
        argv += ["--nproc-per-node", str(step.procs)]
    if (step.folder / RUN_DIR / "last.pt").is_file():
        argv.append("--resume")
    return [argv]
