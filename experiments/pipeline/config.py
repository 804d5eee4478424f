"""The pipeline's JSON config: datasets, teacher, rehab, student, export, eval.

    {"name": "compact", "out": "runs/pipeline/compact", "threads": 2, "nproc_per_node": 1,
     "data": {"<name>": {"command": "gen-data" | "gen-targeted", "args": {"<flag>": value}}},
     "teacher": {"data": ["<name>", ...], "data_weights": [..] | null, "train": {TrainConfig fields}},
     "rehab":   {"data": "<name>", "tau": 0.1, "tokens": null},
     "student": {"data": ["rehab" | "<name>", ...], "data_weights": [..] | null, "train": {...}},
     "finetune": {"data": [...], "data_weights": [..] | null, "train": {...}, "rehab": "<name>"} | [{...}, ...],
     "export":  {"tokens": 28, "aspect": 1.767},
     "eval":    {"splits": ["<name>", ...], "models": ["student", "teacher", "sensor"], "args": {...},
                 "external": {"<name>": "<dataset folder>"}},
     "ablations": {"<name>": {"label": "...", "tau": 0.0, "student_data": [...], "data_weights": [...]}},
     "label_quality": {"data": "<name>"},
     "nav_check": {"data": "<name>"},
     "card": {"check": "<eval split>"},
     "report": [{"title": "...", "rows": ["base", "student", ...], "check": "ordered" | "best:<row>" | "none",
                 "paper": "the paper's direction of effect"}]}

`ablations` (optional): students trained like `student` with one thing changed and
evaluated like it (from their checkpoints): `tau` rehabilitates the real data again
at that tau (the student's "rehab" then means that dataset), `student_data` /
`data_weights` replace the student's datasets. `label_quality` (optional): a held-out
dataset with sensor labels and clean truth; it is rehabilitated at every tau used,
only to score the labels (never trained on). `eval.external` (optional): datasets
outside the pipeline (e.g. the real D435 frames in data/) evaluated like the splits. `report` (optional): the ablation tables
of report.md, rows named by ablation (or "student", the pipeline's own), listed worst
first when `check` is "ordered" (the report says whether transparent AbsRel falls
along them on each split). `card` (optional): `check` names a small eval split whose
gen-data arguments and student metrics the model card records, for a test to regenerate.
`nav_check` (optional): a held-out gen-data dataset on which step `nav-check` runs
`optigeo nav-check` (the costmap's marking rule, open loop) for the sensor and every
exported student; the report and the card show its rates.

`finetune` (optional): the student trained further from its checkpoint (`TrainConfig.init`),
e.g. for metric depth at the robot camera; same model and overrides as the student. Its
`rehab` (optional) names a sensor-labelled dataset rehabilitated for it alone (step
`rehab-finetune`, the pipeline's tau), e.g. frames from the robot's own camera mount; its
"rehab" then means that dataset. It is exported and evaluated as `export-finetune` /
`eval-finetune`, and it is the model the card describes and `--ship` copies; the ablation
tables compare the students before it. A list of such objects chains stages: stage k
(`finetune-k`, `export-finetune-k`, `eval-finetune-k`) starts from stage k-1's weights and
the last one is shipped; a later stage's `rehab` may only repeat the first's.

`parent` (optional): {"onnx": "<file>", "card": "<its card.json>", "sha256": "<of the file>"},
an ONNX this (or another) pipeline exported and shipped, e.g. `compact`'s student kept in
models/legacy/. The config then has no teacher, rehab or student: its `finetune` stages
start from the file (`TrainConfig.init`, so each sets `freeze_norm`: the export folded the
BatchNorm statistics), the eval's `sensor` rows are its own, and the card carries the
parent's card (its lineage, commands, data and seeds). A file whose SHA-256 is not the
config's is refused, so a stage's key names the exact weights it started from.

`nproc_per_node` (optional, default 1): DDP ranks of every training (`optigeo train
--nproc-per-node`, torchrun). `args` are the command's own flags without the dashes (`"views-per-world": 8`); lists
become comma lists. The pipeline sets every path (`--out`, a training config's
`data` and `out`) itself, so those may not appear. Everything is checked when the
config is read, with the commands' own parsers: a bad value names its field.
"""

from __future__ import annotations

import argparse
import importlib
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

from optigeo.atomic import file_sha256, read_json_object

DATA_COMMANDS = {"gen-data": "experiments.commands.gen_data", "gen-targeted": "experiments.commands.gen_targeted"}
EVAL_MODELS = ("student", "student-metric", "teacher", "sensor")  # student-metric: the student, not aligned
REHAB_NAME = "rehab"  # the student's name for the rehabilitated dataset
SECTIONS = ("name", "out", "threads", "data", "teacher", "rehab", "student", "export", "eval")
RECIPE = ("teacher", "rehab", "student")  # what a config with a parent has instead
OPTIONAL = ("threads", "nproc_per_node", "finetune", "ablations", "label_quality", "nav_check", "report", "card",
            "parent")
PARENT_FIELDS = ("onnx", "card", "sha256")
REPORT_FIELDS = ("title", "rows", "check", "paper")
ABLATION_FIELDS = ("label", "tau", "student_data", "data_weights")
MAIN_STUDENT = "student"  # the ablation tables' name for the pipeline's own student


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
    taken = sorted({"data", "out", "data_weights", "init"} & set(d["train"]))
    if taken:
        raise ValueError(f"{where}.train: {taken} are set by the pipeline; remove them")
    spec = TrainSpec(data, dict(d["train"]), None if d.get("data_weights") is None else tuple(d["data_weights"]))
    TrainConfig.from_dict(spec.config([f"d{i}" for i in range(len(data))], "o"), where=f"{where}.train")
    return spec


@dataclass(frozen=True)
class Ablation:
    """A student trained like the pipeline's with `tau` (rehab) or its datasets changed."""

    name: str
    label: str
    tau: float | None
    student: TrainSpec


def _ablations(d: dict, where: str, student: TrainSpec, names: set[str], main_tau: float) -> tuple[Ablation, ...]:
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected an object of named ablations")
    out = []
    for name, a in d.items():
        at = f"{where}.{name}"
        if not (isinstance(name, str) and name.replace("-", "").replace(".", "").replace("_", "").isalnum()
                and name != MAIN_STUDENT):
            raise ValueError(f"{at}: a name of letters, digits, '.', '-', '_' (not {MAIN_STUDENT!r})")
        if not isinstance(a, dict) or set(a) - set(ABLATION_FIELDS) or not set(a) - {"label"}:
            raise ValueError(f"{at}: expected some of {list(ABLATION_FIELDS)} (and one change)")
        tau = a.get("tau")
        if tau is not None and not (isinstance(tau, (int, float)) and 0 <= tau < 1):
            raise ValueError(f"{at}.tau={tau!r}: expected a number in [0, 1)")
        data = a.get("student_data", list(student.data))
        weights = a.get("data_weights", None if "student_data" in a else student.data_weights)
        spec = _train_spec({"data": data, "data_weights": weights, "train": student.train}, at, names)
        if tau is not None and REHAB_NAME not in spec.data:
            raise ValueError(f"{at}: tau changes the rehab data, which its student_data does not use")
        out.append(Ablation(name, str(a.get("label", name)), None if tau is None or tau == main_tau else float(tau),
                            spec))
    return tuple(out)


@dataclass(frozen=True)
class PipelineConfig:
    """A whole pipeline (see the module docstring); built by `load_config`."""

    name: str
    out: str
    data: dict[str, dict]
    teacher: TrainSpec | None  # None (and rehab, student) with a parent
    rehab: dict | None
    student: TrainSpec | None
    export: dict
    eval: dict
    threads: int = 2
    nproc_per_node: int = 1
    finetune: tuple[TrainSpec, ...] = ()  # chained stages from the student's weights (the last is shipped)
    finetune_rehab: str | None = None  # the dataset rehabilitated for the fine-tune alone (None: the student's)
    ablations: tuple[Ablation, ...] = ()
    label_quality: str | None = None  # a held-out sensor-labelled dataset, rehabilitated only to be scored
    nav_check: str | None = None  # a held-out gen-data dataset for `optigeo nav-check`
    report: tuple[dict, ...] = ()
    card: dict = field(default_factory=dict)
    path: str = ""  # the file it was read from (the command in the model card)
    source: dict = field(default_factory=dict)  # the JSON as read, recorded in the outputs
    parent: dict | None = None  # PARENT_FIELDS, the parent card's model and model_overrides, and the card

    @property
    def model(self) -> dict:
        """{"model", "model_overrides"} of every training stage (the student's or the parent's)."""
        train = self.parent if self.student is None else self.student.train
        return {"model": train["model"], "model_overrides": train.get("model_overrides", {})}

    def taus(self) -> list[float]:
        """Every rehab tau in use: the pipeline's, then the ablations' own."""
        own = sorted({a.tau for a in self.ablations if a.tau is not None})
        return [] if self.rehab is None else [float(self.rehab.get("tau", 0.1)), *own]


def parse_config(d: dict, where: str = "config") -> PipelineConfig:
    """Validate a config object; ValueError naming the field and the problem."""
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected a JSON object")
    parent = _parent(d.get("parent"), f"{where}.parent")
    required = set(SECTIONS) - (set(RECIPE) if parent else set())
    unknown = sorted(set(d) - set(SECTIONS) - set(OPTIONAL))
    missing = sorted(required - set(d) - set(OPTIONAL))
    if unknown or missing:
        raise ValueError(f"{where}: unknown sections {unknown}, missing {missing}; valid: {list(SECTIONS)} "
                         f"(optional: {list(OPTIONAL)})")
    if parent:
        clash = sorted(set(d) & {*RECIPE, "ablations", "label_quality", "report"})
        if clash or "finetune" not in d:
            raise ValueError(f"{where}: a config with a parent fine-tunes it (finetune is required) and has no "
                             f"{clash or list(RECIPE)}")
    if not isinstance(d["name"], str) or not d["name"] or not isinstance(d["out"], str) or not d["out"]:
        raise ValueError(f"{where}: name and out must be non-empty strings")
    threads = d.get("threads", 2)
    if not isinstance(threads, int) or not 1 <= threads <= 64:
        raise ValueError(f"{where}.threads={threads!r}: expected an integer in 1..64")
    procs = d.get("nproc_per_node", 1)
    if not isinstance(procs, int) or isinstance(procs, bool) or not 1 <= procs <= 1024:
        raise ValueError(f"{where}.nproc_per_node={procs!r}: expected an integer in 1..1024")
    data = d["data"]
    if not isinstance(data, dict) or not data or REHAB_NAME in data:
        raise ValueError(f"{where}.data: expected named datasets (not called {REHAB_NAME!r})")
    for name, spec in data.items():
        if not isinstance(spec, dict) or spec.get("command") not in DATA_COMMANDS or set(spec) - {"command", "args"}:
            raise ValueError(f"{where}.data.{name}: expected {{\"command\": one of {sorted(DATA_COMMANDS)}, "
                             "\"args\": {...}}")
        _check_flags(DATA_COMMANDS[spec["command"]], spec.get("args", {}), f"{where}.data.{name}", {"out": "x"})
    teacher = rehab = student = None
    if parent is None:
        teacher = _train_spec(d["teacher"], f"{where}.teacher", set(data))
        rehab = d["rehab"]
        if not isinstance(rehab, dict) or rehab.get("data") not in data:
            raise ValueError(f"{where}.rehab.data: must name one of {sorted(data)}")
        args = {k: v for k, v in rehab.items() if k != "data"}
        _check_flags("experiments.commands.rehab", args, f"{where}.rehab",
                     {"teacher": "t.pt", "data": "d", "out": "o", "threads": threads})
        student = _train_spec(d["student"], f"{where}.student", set(data) | {REHAB_NAME})
    finetune, finetune_rehab = _finetune(d.get("finetune"), f"{where}.finetune",
                                         parent if student is None else student.train, set(data), parent is not None)
    _check_flags("experiments.commands.export", d["export"], f"{where}.export", {"out": "x.onnx"}, ("last.pt",))
    ev = d["eval"] if isinstance(d["eval"], dict) else {}
    splits, models = ev.get("splits", []), ev.get("models", [])
    external = ev.get("external", {})
    allowed = [m for m in EVAL_MODELS if not (parent and m == "teacher")]
    if (set(ev) - {"splits", "models", "args", "external"} or not splits or any(s not in data for s in splits)
            or not models or any(m not in allowed for m in models) or not isinstance(external, dict)
            or set(external) & set(data)):
        raise ValueError(f"{where}.eval: splits must name some of {sorted(data)}, models some of {allowed}"
                         ", args (optional) eval's flags, external (optional) {name: dataset folder} with names "
                         "not used by data")
    for name, folder in external.items():
        if not isinstance(folder, str) or not Path(folder).is_dir():
            raise ValueError(f"{where}.eval.external.{name}: {folder!r} is not a dataset folder")
    _check_flags("experiments.commands.eval", ev.get("args", {}), f"{where}.eval.args",
                 {"model": "m", "data": "d", "json": "j", "threads": threads, "force": True})
    ablations = () if student is None else _ablations(d.get("ablations", {}), f"{where}.ablations", student,
                                                      set(data) | {REHAB_NAME}, rehab.get("tau", 0.1))
    quality = d.get("label_quality")
    if quality is not None and (not isinstance(quality, dict) or set(quality) != {"data"}
                                or quality["data"] not in data):
        raise ValueError(f"{where}.label_quality: expected {{\"data\": one of {sorted(data)}}}")
    quality = None if quality is None else quality["data"]
    nav = d.get("nav_check")
    if nav is not None and (not isinstance(nav, dict) or set(nav) != {"data"} or nav["data"] not in data
                            or data[nav["data"]]["command"] != "gen-data"):
        raise ValueError(f"{where}.nav_check: expected {{\"data\": one of the gen-data datasets}} "
                         "(its frames carry the camera pose)")
    nav = None if nav is None else nav["data"]
    stages = (*((student,) if student else ()), *finetune, *(a.student for a in ablations))
    trained = ({n for s in stages for n in s.data} | {finetune_rehab}
               | (set() if teacher is None else {*teacher.data, rehab["data"]}))
    overlap = sorted((set(splits) | {quality, nav} - {None}) & trained)
    if overlap:
        raise ValueError(f"{where}: {overlap} are evaluated (eval.splits / label_quality / nav_check) and also "
                         "trained on; "
                         "held-out splits must stay held out")
    tables = _report(d.get("report", []), f"{where}.report", {MAIN_STUDENT, *(a.name for a in ablations)})
    card = d.get("card", {})
    if not isinstance(card, dict) or set(card) - {"check"} or card.get("check", splits[0]) not in splits:
        raise ValueError(f"{where}.card: expected {{\"check\": one of eval.splits {splits}}}")
    return PipelineConfig(d["name"], d["out"], dict(data), teacher, None if rehab is None else dict(rehab), student,
                          dict(d["export"]),
                          {"splits": list(splits), "models": list(models), "args": dict(ev.get("args", {})),
                           **({"external": dict(external)} if external else {})},
                          threads, procs, finetune, finetune_rehab, ablations, quality, nav, tables, dict(card),
                          source=d, parent=parent)


def _parent(d, where: str) -> dict | None:
    """The parent section checked against its files: PARENT_FIELDS plus the card's model."""
    if d is None:
        return None
    if not isinstance(d, dict) or set(d) != set(PARENT_FIELDS) or not all(isinstance(v, str) for v in d.values()):
        raise ValueError(f"{where}: expected {{\"onnx\": file, \"card\": its card.json, \"sha256\": of the file}}")
    for name in ("onnx", "card"):
        if not Path(d[name]).is_file():
            raise ValueError(f"{where}.{name}: {d[name]!r} is not a file")
    have = file_sha256(Path(d["onnx"]))
    if have != d["sha256"]:
        raise ValueError(f"{where}: {d['onnx']} has sha256 {have}, the config names {d['sha256']}; "
                         "the file is not the parent this config was written for")
    card = read_json_object(d["card"], "parent card")
    if card.get("onnx", {}).get("sha256") != have or "model" not in card:
        raise ValueError(f"{where}.card: {d['card']} is not the card of {d['onnx']} (its sha256 differs)")
    return {**d, "model": card["model"], "model_overrides": card.get("model_overrides", {}), "parent_card": card}


def finetune_name(stage: int) -> str:
    """The step name of fine-tune stage `stage` (0-based): finetune, finetune-2, finetune-3, ..."""
    return "finetune" if stage == 0 else f"finetune-{stage + 1}"


def _finetune(d, where: str, model: dict, data: set[str],
              from_parent: bool = False) -> tuple[tuple[TrainSpec, ...], str | None]:
    """The fine-tune stages (one object or a list of them) and the dataset rehabilitated for
    them. `model`: the TrainConfig fields "model" / "model_overrides" every stage must keep.
    From a parent there is no teacher to rehabilitate with, and every stage freezes its
    BatchNorm statistics (the parent's were folded by its export)."""
    if d is None:
        return (), None
    items = d if isinstance(d, list) else [d]
    if not items or not all(isinstance(ft, dict) for ft in items):
        raise ValueError(f"{where}: expected a stage object or a non-empty list of them")
    rehab = items[0].get("rehab")
    if rehab is not None and (rehab not in data or from_parent):
        raise ValueError(f"{where}.rehab: must name one of {sorted(data)} (and there is no rehab from a parent)")
    same = ("model", "model_overrides")
    stages = []
    for i, ft in enumerate(items):
        at = where if isinstance(d, dict) else f"{where}[{i}]"
        if i > 0 and ft.get("rehab", rehab) != rehab:
            raise ValueError(f"{at}.rehab: a later stage may only repeat the first stage's ({rehab!r})")
        spec = _train_spec({k: v for k, v in ft.items() if k != "rehab"}, at,
                           data if from_parent else data | {REHAB_NAME})
        want = {"model": model.get("model"), "model_overrides": model.get("model_overrides") or {}}
        if {"model": spec.train.get("model"), "model_overrides": spec.train.get("model_overrides") or {}} != want:
            raise ValueError(f"{at}.train: {list(same)} must be the {'parent' if from_parent else 'student'}'s, "
                             f"{list(want.values())} (it starts from those weights)")
        if from_parent and spec.train.get("freeze_norm") is not True:
            raise ValueError(f"{at}.train: freeze_norm must be true (it starts from the parent's ONNX, whose "
                             "export folded the BatchNorm statistics)")
        stages.append(spec)
    return tuple(stages), rehab


def _report(tables: list, where: str, students: set[str]) -> tuple[dict, ...]:
    if not isinstance(tables, list):
        raise ValueError(f"{where}: expected a list of tables")
    for i, t in enumerate(tables):
        at = f"{where}[{i}]"
        if not isinstance(t, dict) or set(t) != set(REPORT_FIELDS):
            raise ValueError(f"{at}: expected the fields {list(REPORT_FIELDS)}")
        rows = t["rows"]
        if not isinstance(rows, list) or not rows or any(r not in students for r in rows):
            raise ValueError(f"{at}.rows: {rows!r} must name some of {sorted(students)}")
        check = t["check"]
        if not (check in ("ordered", "none") or (isinstance(check, str) and check.startswith("best:")
                                                 and check[5:] in rows)):
            raise ValueError(f"{at}.check={check!r}: expected 'ordered', 'none' or 'best:<one of its rows>'")
    return tuple(dict(t) for t in tables)


def load_config(path: str | os.PathLike) -> PipelineConfig:
    d = read_json_object(path, "pipeline config")
    return replace(parse_config(d, where=str(path)), path=str(path))
