"""The pipeline's JSON config: datasets, teacher, rehab, student, export, eval.

    {"name": "compact", "out": "runs/pipeline/compact", "threads": 2,
     "data": {"<name>": {"command": "gen-data" | "gen-targeted", "args": {"<flag>": value}}},
     "teacher": {"data": ["<name>", ...], "data_weights": [..] | null, "train": {TrainConfig fields}},
     "rehab":   {"data": "<name>", "tau": 0.1, "tokens": null},
     "student": {"data": ["rehab" | "<name>", ...], "data_weights": [..] | null, "train": {...}},
     "export":  {"tokens": 28, "aspect": 1.767},
     "eval":    {"splits": ["<name>", ...], "models": ["student", "teacher", "sensor"], "args": {...}}}

`args` are the command's own flags without the dashes (`"views-per-world": 8`); lists
become comma lists. The pipeline sets every path (`--out`, a training config's
`data` and `out`) itself, so those may not appear. Everything is checked when the
config is read, with the commands' own parsers: a bad value names its field.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

DATA_COMMANDS = {"gen-data": "experiments.commands.gen_data", "gen-targeted": "experiments.commands.gen_targeted"}
EVAL_MODELS = ("student", "teacher", "sensor")
REHAB_NAME = "rehab"  # the student's name for the rehabilitated dataset
SECTIONS = ("name", "out", "threads", "data", "teacher", "rehab", "student", "export", "eval")


def flag_args(args: dict) -> list[str]:
    """Flags of a command from an object: {"views-per-world": 8, "worlds": ["a", "b"], "force": true}
    -> ["--views-per-world", "8", "--worlds", "a,b", "--force"] (false / null flags are left out)."""
    out: list[str] = []
    for k, v in args.items():
        if v is True:
            out.append(f"--{k}")
        elif v is False or v is None:
            continue
        else:
            out += [f"--{k}", ",".join(map(str, v)) if isinstance(v, (list, tuple)) else str(v)]
    return out


def _check_flags(module: str, args: dict, where: str, required: dict[str, str],
                 positional: tuple[str, ...] = ()) -> None:
    """Parse `args` (plus the pipeline-set `required` flags and `positional` arguments)
    with the command's own parser."""
    if not isinstance(args, dict):
        raise ValueError(f"{where}: expected an object of flags, got {type(args).__name__}")
    taken = sorted(set(args) & set(required))
    if taken:
        raise ValueError(f"{where}: {taken} are set by the pipeline; remove them")
    parser = argparse.ArgumentParser(prog=where, exit_on_error=False, add_help=False)
    importlib.import_module(module).add_arguments(parser)
    try:
        _, extra = parser.parse_known_args([*positional, *flag_args({**required, **args})])
    except argparse.ArgumentError as exc:
        raise ValueError(f"{where}: {exc}") from None
    if extra:
        raise ValueError(f"{where}: unknown flags {extra}")


@dataclass(frozen=True)
class TrainSpec:
    """One training stage: dataset names, their sampling weights, TrainConfig fields (no data/out)."""

    data: tuple[str, ...]
    train: dict
    data_weights: tuple[float, ...] | None = None

    def config(self, data_dirs: list[str], out: str) -> dict:
        """The TrainConfig fields of this stage given its datasets' folders and output folder."""
        return {**self.train, "data": data_dirs, "out": out,
                "data_weights": None if self.data_weights is None else list(self.data_weights)}


def _train_spec(d: dict, where: str, names: set[str]) -> TrainSpec:
    from optigeo.train import TrainConfig

    if not isinstance(d, dict) or set(d) - {"data", "data_weights", "train"} or "train" not in d or "data" not in d:
        raise ValueError(f"{where}: expected {{\"data\": [...], \"data_weights\": [...] | null, \"train\": {{...}}}}")
    data = tuple(d["data"])
    unknown = [n for n in data if n not in names]
    if not data or unknown:
        raise ValueError(f"{where}.data: {list(data)} must name some of {sorted(names)}")
    taken = sorted({"data", "out", "data_weights"} & set(d["train"]))
    if taken:
        raise ValueError(f"{where}.train: {taken} are set by the pipeline; remove them")
    spec = TrainSpec(data, dict(d["train"]), None if d.get("data_weights") is None else tuple(d["data_weights"]))
    TrainConfig.from_dict(spec.config([f"d{i}" for i in range(len(data))], "o"), where=f"{where}.train")
    return spec


@dataclass(frozen=True)
class PipelineConfig:
    """A whole pipeline (see the module docstring); built by `load_config`."""

    name: str
    out: str
    data: dict[str, dict]
    teacher: TrainSpec
    rehab: dict
    student: TrainSpec
    export: dict
    eval: dict
    threads: int = 2
    source: dict = field(default_factory=dict)  # the JSON as read, recorded in the outputs


def parse_config(d: dict, where: str = "config") -> PipelineConfig:
    """Validate a config object; ValueError naming the field and the problem."""
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected a JSON object")
    unknown, missing = sorted(set(d) - set(SECTIONS)), sorted(set(SECTIONS) - set(d) - {"threads"})
    if unknown or missing:
        raise ValueError(f"{where}: unknown sections {unknown}, missing {missing}; valid: {list(SECTIONS)}")
    if not isinstance(d["name"], str) or not d["name"] or not isinstance(d["out"], str) or not d["out"]:
        raise ValueError(f"{where}: name and out must be non-empty strings")
    threads = d.get("threads", 2)
    if not isinstance(threads, int) or not 1 <= threads <= 64:
        raise ValueError(f"{where}.threads={threads!r}: expected an integer in 1..64")
    data = d["data"]
    if not isinstance(data, dict) or not data or REHAB_NAME in data:
        raise ValueError(f"{where}.data: expected named datasets (not called {REHAB_NAME!r})")
    for name, spec in data.items():
        if not isinstance(spec, dict) or spec.get("command") not in DATA_COMMANDS or set(spec) - {"command", "args"}:
            raise ValueError(f"{where}.data.{name}: expected {{\"command\": one of {sorted(DATA_COMMANDS)}, "
                             "\"args\": {...}}")
        _check_flags(DATA_COMMANDS[spec["command"]], spec.get("args", {}), f"{where}.data.{name}", {"out": "x"})
    teacher = _train_spec(d["teacher"], f"{where}.teacher", set(data))
    rehab = d["rehab"]
    if not isinstance(rehab, dict) or rehab.get("data") not in data:
        raise ValueError(f"{where}.rehab.data: must name one of {sorted(data)}")
    args = {k: v for k, v in rehab.items() if k != "data"}
    _check_flags("experiments.commands.rehab", args, f"{where}.rehab",
                 {"teacher": "t.pt", "data": "d", "out": "o", "threads": threads})
    student = _train_spec(d["student"], f"{where}.student", set(data) | {REHAB_NAME})
    _check_flags("experiments.commands.export", d["export"], f"{where}.export", {"out": "x.onnx"}, ("last.pt",))
    ev = d["eval"] if isinstance(d["eval"], dict) else {}
    splits, models = ev.get("splits", []), ev.get("models", [])
    if (set(ev) - {"splits", "models", "args"} or not splits or any(s not in data for s in splits) or not models
            or any(m not in EVAL_MODELS for m in models)):
        raise ValueError(f"{where}.eval: splits must name some of {sorted(data)}, models some of {list(EVAL_MODELS)}"
                         ", args (optional) eval's flags")
    _check_flags("experiments.commands.eval", ev.get("args", {}), f"{where}.eval.args",
                 {"model": "m", "data": "d", "json": "j", "threads": threads, "force": True})
    overlap = sorted(set(splits) & (set(teacher.data) | set(student.data) | {rehab["data"]}))
    if overlap:
        raise ValueError(f"{where}.eval.splits: {overlap} are also trained on; held-out splits must stay held out")
    return PipelineConfig(d["name"], d["out"], dict(data), teacher, dict(rehab), student, dict(d["export"]),
                          {"splits": list(splits), "models": list(models), "args": dict(ev.get("args", {}))},
                          threads, d)


def load_config(path: str | os.PathLike) -> PipelineConfig:
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"--config {str(p)!r}: no such file")
    try:
        d = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: invalid JSON ({exc})") from None
    return parse_config(d, where=str(p))
