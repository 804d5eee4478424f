"""`optigeo pipeline`: a tiny config runs end to end (data -> teacher -> rehab -> student ->
export -> eval), a rerun does no work, an interrupted training resumes, and bad configs
are refused before anything is created."""

from __future__ import annotations

import copy
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiments.cli import main
from experiments.commands.pipeline import run_inline
from experiments.io import create_output_dir
from experiments.pipeline.card import verify_card
from experiments.pipeline.config import flag_args, load_config, parse_config
from experiments.pipeline.runner import LOCK_FILE, run_child, run_pipeline
from experiments.pipeline.steps import build_steps, commands, shipped

torch = pytest.importorskip("torch", reason="the pipeline trains")  # imported before any renderer runs
torch.set_num_threads(1)

REPO = Path(__file__).resolve().parents[1]
TRAIN = {"model": "optigeo-ti8", "model_overrides": {"dim_proj": 32, "head_widths": [16, 16, 16]}, "steps": 2,
         "batch_size": 2, "amp": "none", "device": "cpu", "threads": 1, "progress": False, "ckpt_every": 1,
         "augment": {"tokens": 24, "aspect": 1.5}, "seed": 0,
         "loss": {"local_num_patches": [4, 16, 64], "global_align_resolution": 24}}
GEN = {"worlds": "glass_door", "views-per-world": 2, "size": "96x64"}
TINY = {
    "name": "tiny", "out": "", "threads": 1,
    "data": {
        "real": {"command": "gen-data", "args": {**GEN, "frames": 4, "label": "sensor", "seed": 1000000000}},
        "synthetic": {"command": "gen-targeted", "args": {"subset": "general", "scenes": 1, "views": 2,
                                                          "size": "64x48", "renderer": "mujoco", "seed": 1100000000}},
        "heldout": {"command": "gen-data", "args": {**GEN, "frames": 2, "label": "truth", "seed": 1500000000}},
        "heldout_sensor": {"command": "gen-data", "args": {**GEN, "frames": 2, "label": "sensor",
                                                           "seed": 1500000000}},
    },
    "teacher": {"data": ["synthetic"], "train": TRAIN},
    "rehab": {"data": "real", "tau": 0.1},
    "student": {"data": ["rehab", "synthetic"], "data_weights": [2, 1], "train": TRAIN},
    "export": {"tokens": 24, "aspect": 1.5},
    "eval": {"splits": ["heldout"], "models": ["student", "teacher", "sensor"], "args": {"tokens": 24}},
    "ablations": {"base": {"label": "Base", "student_data": ["real", "synthetic"]}, "refine": {"tau": 0.0}},
    "label_quality": {"data": "heldout_sensor"},
    "nav_check": {"data": "heldout"},
    "card": {"check": "heldout"},
    "report": [{"title": "Rehab ablation", "rows": ["base", "refine", "student"], "check": "ordered",
                "paper": "Base > +Refine > +Trim+Refine"}],
}
MAIN = ["teacher", "rehab", "student", "export", "eval"]
ABLATION_STEPS = ["student-base", "export-base", "eval-base", "rehab-tau0", "student-refine", "export-refine",
                  "eval-refine", "quality-tau0.1", "quality-tau0", "nav-check"]


def _write(folder: Path, d: dict) -> Path:
    path = folder / "cfg.json"
    path.write_text(json.dumps(d))
    return path


def _tiny(out: Path) -> dict:
    d = copy.deepcopy(TINY)
    d["out"] = str(out)
    return d


@pytest.mark.parametrize("name", sorted(p.name for p in (REPO / "experiments" / "configs").glob("pipeline_*.json")))
def test_shipped_configs_parse(name):
    cfg = load_config(REPO / "experiments" / "configs" / name)
    names = [s.name for s in build_steps(cfg, Path("/nonexistent/out"))]
    if cfg.parent is not None:  # the robot stages start from compact's shipped student
        assert "teacher" not in names and names[len(cfg.data):len(cfg.data) + 2] == ["eval", "finetune"]
        return
    assert [n for n in names if n in MAIN] == MAIN and names.index("teacher") == len(cfg.data)
    assert all(f"student-{a.name}" in names and f"eval-{a.name}" in names for a in cfg.ablations)


def test_tiny_pipeline_end_to_end_then_cached(tmp_path):
    out = tmp_path / "pipe"
    # in this process (torch is imported above, before any renderer): no start-up per command
    result = run_pipeline(parse_config(_tiny(out)), runner=run_inline, say=lambda s: None)
    names = [s["name"] for s in result["steps"]]
    data = ["data-real", "data-synthetic", "data-heldout", "data-heldout_sensor"]
    assert names == data + MAIN + ABLATION_STEPS
    assert [s["status"] for s in result["steps"]] == ["ran"] * len(names)
    rec = json.loads((out / "pipeline.json").read_text())
    assert rec["git"] and all(s["commands"] and s["wall_s"] >= 0 for s in rec["steps"])
    assert any("--label sensor" in c and "--seed 1000000000" in c for c in rec["steps"][0]["commands"])
    report = (out / "report.md").read_text()
    assert "| rehabilitated | transparent |" in report and "| heldout | sensor | all |" in report
    assert "### Rehab ablation" in report and "(tau.png)" in report
    assert "## Navigation check on `heldout`" in report and "| raw sensor depth | 0." in report
    assert "| Base | all |" in report or "not all rows evaluated yet" in report  # two steps may teach nothing
    assert (out / "tau.png").stat().st_size > 1000
    assert "--tau 0.0" in " ".join(next(s for s in rec["steps"] if s["name"] == "rehab-tau0")["commands"])
    # two training steps teach nothing: every model's eval exists, unscored frames are named
    ev = next(out.glob("eval-????????????"))  # the pipeline's own eval, not an ablation's
    assert sorted(p.name for p in ev.glob("*.json")) == ["heldout__sensor.json", "heldout__student.json",
                                                         "heldout__teacher.json", "stage.json"]
    for m in ("student", "teacher"):
        frames = json.loads((ev / f"heldout__{m}.json").read_text())["frames"]
        assert len(frames) == 2 and (any("error" not in f for f in frames.values())
                                     or f"heldout / {m}: 2 of 2 frames not scored" in report)
    quality = json.loads(next(out.glob("rehab-*/data/label_quality.json")).read_text())["quality"]
    assert quality["frames"] == 4 - len(json.loads(next(out.glob("rehab-*/data/dataset.json")).read_text())["failed"])
    assert set(quality) == {"frames", "sensor", "rehabilitated"}

    # the model card, shipped; the shipped file reproduces its card's check split
    card = json.loads(next(out.glob("export-*/card.json")).read_text())
    assert card["data"]["real"]["frames"] == 4 and card["check"]["gen_data"]["seed"] == 1500000000
    assert card["onnx"]["bytes"] > 0 and "optigeo pipeline" in card["pipeline"]["command"]
    assert 0 <= card["nav_check"]["sensor"]["phantom"] <= 1 and card["nav_check"]["student"]["floor_px"] > 0
    shipped = tmp_path / "models"
    assert main(["pipeline", "--config", str(_write(tmp_path, _tiny(out))), "--ship", str(shipped)]) == 0
    assert sorted(p.name for p in shipped.iterdir()) == ["README.md", "optigeo-student.card.json",
                                                       "optigeo-student.onnx"]
    again = tmp_path / "models-again"  # --report --ship: the same files, nothing run
    assert main(["pipeline", "--config", str(_write(tmp_path, _tiny(out))), "--report", "--ship", str(again)]) == 0
    assert all((again / p.name).read_bytes() == p.read_bytes() for p in shipped.iterdir())
    if card["check"]["summary"]:  # two training steps may leave every frame unscored
        assert verify_card(shipped / "optigeo-student.card.json", shipped / "optigeo-student.onnx",
                           tmp_path / "verify", run_inline) == []

    calls = []
    again = run_pipeline(parse_config(_tiny(out)), runner=lambda argv, log: calls.append(argv) or 0,
                         say=lambda s: None)
    assert calls == [] and [s["status"] for s in again["steps"]] == ["cached"] * len(names)

    # a changed student reruns the students and what reads them, nothing upstream
    changed = _tiny(out)
    changed["student"]["train"] = {**TRAIN, "steps": 3}
    cfg = parse_config(changed)
    todo = [s.name for s in build_steps(cfg, out.resolve()) if s.done() is None]
    # (the ablation students share its training settings)
    assert todo == ["student", "export", "eval", "student-base", "export-base", "eval-base", "student-refine",
                    "export-refine", "eval-refine", "nav-check"]


def test_finetune_starts_from_the_student_and_is_the_shipped_model(tmp_path):
    d = _tiny(tmp_path / "p")
    assert shipped({s.name: s for s in build_steps(parse_config(d), tmp_path)})[1].name == "export"
    d["finetune"] = {"data": ["rehab"], "train": {**TRAIN, "steps": 3}}
    steps = {s.name: s for s in build_steps(parse_config(d), tmp_path)}
    names = list(steps)
    assert names[names.index("eval") + 1:names.index("eval") + 4] == ["finetune", "export-finetune", "eval-finetune"]
    ft = steps["finetune"]
    assert ft.train["init"] == str(steps["student"].folder / "run" / "last.pt") and "student" in ft.deps
    assert steps["eval-finetune"].params["models"] == ["student"]
    assert [s.name for s in shipped(steps)] == ["finetune", "export-finetune", "eval-finetune"]
    for bad, match in (({"model": "optigeo-r18"}, "must be the student's"), ({"init": "x.pt"}, "set by the pipeline")):
        d["finetune"]["train"] = {**TRAIN, **bad}
        with pytest.raises(ValueError, match=match):
            parse_config(d)


def test_finetune_stages_chain_and_the_last_is_shipped(tmp_path):
    """A list of fine-tune stages: each starts from the one before; one stage keeps its old key."""
    d = _tiny(tmp_path / "p")
    one = {"data": ["rehab"], "train": {**TRAIN, "steps": 3}}
    d["finetune"] = one
    single = {s.name: s for s in build_steps(parse_config(d), tmp_path)}
    d["finetune"] = [one, {"data": ["synthetic"], "train": {**TRAIN, "steps": 2, "seed": 2}}]
    steps = {s.name: s for s in build_steps(parse_config(d), tmp_path)}
    assert steps["finetune"].key == single["finetune"].key
    second = steps["finetune-2"]
    assert second.train["init"] == str(steps["finetune"].folder / "run" / "last.pt") and "finetune" in second.deps
    assert [s.name for s in shipped(steps)] == ["finetune-2", "export-finetune-2", "eval-finetune-2"]
    assert {"finetune", "finetune-2"} <= {n for n in steps["nav-check"].params["models"]}
    for bad, match in (([], "non-empty list"), ([one, {**one, "rehab": "real"}], r"finetune\[1\].rehab"),
                       ([one, {**one, "train": {**TRAIN, "model": "optigeo-r18"}}], "must be the student's")):
        d["finetune"] = bad
        with pytest.raises(ValueError, match=match):
            parse_config(d)


def test_finetune_rehab_rehabilitates_its_own_dataset(tmp_path):
    """finetune.rehab: the robot camera's sensor frames rehabilitated for the fine-tune alone."""
    d = _tiny(tmp_path / "p")
    d["data"]["robot"] = {"command": "gen-data", "args": {**GEN, "frames": 2, "label": "sensor", "pose": "robot",
                                                          "seed": 1400000000}}
    d["finetune"] = {"data": ["rehab", "synthetic"], "rehab": "robot", "train": {**TRAIN, "steps": 3}}
    steps = {s.name: s for s in build_steps(parse_config(d), tmp_path)}
    own = steps["rehab-finetune"]
    assert own.deps == ["teacher", "data-robot"] and own.argv[0][own.argv[0].index("--tau") + 1] == "0.1"
    assert steps["finetune"].train["data"][0] == str(own.folder / "data")
    assert steps["student"].train["data"][0] == str(steps["rehab"].folder / "data")  # the student's is unchanged
    for bad, match in (("nowhere", "finetune.rehab"), ("heldout", "also trained on")):
        d["finetune"]["rehab"] = bad
        d["eval"]["splits"] = ["heldout"]
        with pytest.raises(ValueError, match=match):
            parse_config(d)


def test_child_runner_runs_a_command_and_logs_it(tmp_path):
    """The default runner: `optigeo ARGV` in a fresh interpreter, output appended to the log."""
    log = tmp_path / "step.log"
    assert run_child(["worlds"], log) == 0
    assert run_child(["gen-data", "--out", str(tmp_path / "x"), "--frames", "0"], log) == 2
    text = log.read_text()
    assert text.startswith("$ optigeo worlds\n") and "glass_door" in text and "frames=0" in text


def test_interrupted_training_resumes_from_its_checkpoint(tmp_path):
    cfg = parse_config(_tiny(tmp_path / "p"))
    teacher = next(s for s in build_steps(cfg, (tmp_path / "p").resolve()) if s.name == "teacher")
    assert commands(teacher) == [["train", "--config", str(teacher.folder / "train_config.json")]]
    (teacher.folder / "run").mkdir(parents=True)
    (teacher.folder / "run" / "last.pt").write_bytes(b"checkpoint")  # killed after a checkpoint
    assert commands(teacher)[0][-1] == "--resume"


def test_killed_pipeline_stops_its_training_and_the_rerun_resumes_it(tmp_path):
    """SIGTERM to a running pipeline also stops the training it runs; the step it was in is
    then rerun with --resume and continues from the last checkpoint, not from step 1."""
    d = _tiny(tmp_path / "p")
    d["teacher"] = {"data": ["synthetic"], "train": {**TRAIN, "steps": 60}}
    path = _write(tmp_path, d)
    teacher = next(s for s in build_steps(parse_config(d), (tmp_path / "p").resolve()) if s.name == "teacher")
    losses = teacher.folder / "run" / "losses.jsonl"
    proc = subprocess.Popen([sys.executable, "-m", "experiments.cli", "pipeline", "--config", str(path),
                             "--only", "data-synthetic,teacher"], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while not (losses.is_file() and len(losses.read_text().splitlines()) >= 3) and time.monotonic() < deadline:
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 128 + signal.SIGTERM
    n = len(losses.read_text().splitlines())
    time.sleep(3)
    assert 3 <= len(losses.read_text().splitlines()) == n < 60, "the training went on after the pipeline was killed"
    assert not (teacher.folder / "stage.json").exists()
    argv = commands(teacher)[0]
    assert argv[-1] == "--resume"
    assert run_child(argv, tmp_path / "resume.log") == 0
    steps = [json.loads(x)["step"] for x in losses.read_text().splitlines()]
    assert steps == list(range(1, 61))  # continued from the checkpoint, each step logged once


@pytest.mark.parametrize("only,match", [
    ("nope", "no step named nope"),
    ("student-base", "needs data-real, data-synthetic"),
    ("student", "needs rehab"),
    ("", "expected step names"),
])
def test_only_refuses_unknown_steps_and_missing_inputs_before_anything(tmp_path, capsys, only, match):
    path = _write(tmp_path, _tiny(tmp_path / "p"))
    assert main(["pipeline", "--config", str(path), "--only", only]) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "p").exists()


def test_a_step_another_process_runs_is_waited_for(tmp_path):
    """The step lock: a second pipeline process blocks on a running step, then finds it done."""
    import fcntl
    import threading

    cfg = parse_config(_tiny(tmp_path / "p"))
    create_output_dir((tmp_path / "p").resolve(), "pipeline")  # as the first process made it
    first = build_steps(cfg, (tmp_path / "p").resolve())[0]
    first.folder.mkdir(parents=True)
    said, ran = [], []
    with open(first.folder / LOCK_FILE, "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        t = threading.Thread(target=run_pipeline, args=(cfg,), daemon=True,
                             kwargs={"runner": lambda argv, log: ran.append(argv) or 0, "say": said.append,
                                     "only": {first.name}})
        t.start()
        time.sleep(1.0)
        assert ran == [] and said == [f"step {first.name}: another pipeline process is running it; waiting"]
        (first.folder / "stage.json").write_text(json.dumps({"key": first.key, "name": first.name}))
    t.join(timeout=30)
    assert ran == [] and said[-1] == f"step {first.name}: cached ({first.folder.name})"


def test_progress_report_shows_what_is_done_and_runs_nothing(tmp_path, capsys):
    d = _tiny(tmp_path / "p")
    cfg = parse_config(d)
    steps = build_steps(cfg, (tmp_path / "p").resolve())
    create_output_dir((tmp_path / "p").resolve(), "pipeline")
    first = steps[0]
    first.folder.mkdir(parents=True)
    (first.folder / "stage.json").write_text(json.dumps({"key": first.key, "name": first.name, "wall_s": 12.5}))
    assert main(["pipeline", "--config", str(_write(tmp_path, d)), "--report"]) == 0
    assert f"1 of {len(steps)} steps done" in capsys.readouterr().out
    report = (tmp_path / "p" / "report.md").read_text()
    assert f"in progress: 1 of {len(steps)} steps done, 12.5 s (0.0 h) of step wall time; `--report`" in report
    assert f"| {first.name} | done | 12.5 |" in report and "| teacher | not run | - |" in report
    assert sorted(p.name for p in (tmp_path / "p").iterdir() if not p.name.startswith(".")) == \
        sorted([first.folder.name, "report.md"])  # nothing ran, no tau plot without results
    assert main(["pipeline", "--config", str(_write(tmp_path, d)), "--report", "--ship", str(tmp_path / "m")]) == 2
    assert "until its shipped model is evaluated" in capsys.readouterr().err and not (tmp_path / "m").exists()


@pytest.mark.parametrize("edit,match", [
    (lambda d: d["data"]["real"]["args"].update(out="x"), "set by the pipeline"),
    (lambda d: d["data"]["real"]["args"].update(label="lidar"), "label"),
    (lambda d: d["data"]["real"]["args"].update(bogus=1), "unknown flags"),
    (lambda d: d["teacher"]["train"].update(steps=0), "steps"),
    (lambda d: d["student"].update(data=["rehab", "nope"]), "student.data"),
    (lambda d: d["eval"].update(splits=["real"]), "held out"),
    (lambda d: d["rehab"].update(tau="x"), "tau"),
    (lambda d: d.update(extra=1), "unknown sections"),
    (lambda d: d["ablations"].update(bad={"tau": 1.5}), "tau"),
    (lambda d: d["ablations"].update(student={"tau": 0.2}), "ablations.student"),
    (lambda d: d["ablations"].update(x={"tau": 0.2, "student_data": ["real"]}), "does not use"),
    (lambda d: d["ablations"].update(x={"label": "only a label"}), "one change"),
    (lambda d: d["ablations"].update(x={"student_data": ["heldout"]}), "held out"),
    (lambda d: d.update(label_quality={"data": "real"}), "held out"),
    (lambda d: d.update(nav_check={"data": "real"}), "held out"),
    (lambda d: d.update(nav_check={"data": "synthetic"}), "nav_check"),
    (lambda d: d["report"][0].update(rows=["nope"]), "report[0].rows"),
    (lambda d: d["report"][0].update(check="best:base2"), "check"),
])
def test_bad_config_refused_before_anything(tmp_path, capsys, edit, match):
    d = _tiny(tmp_path / "new" / "out")
    edit(d)
    path = _write(tmp_path, d)
    assert main(["pipeline", "--config", str(path)]) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "new").exists()


def test_ablation_check_reads_the_transparent_abs_rel_order():
    from experiments.pipeline.report import ablation_tables

    cfg = parse_config(_tiny(Path("/nonexistent")))

    def evals(base, refine, student):
        row = lambda v: {"all": {"abs_rel": v / 2, "mae": 0.01}, "transparent": {"abs_rel": v}}  # noqa: E731
        return {"base": {"heldout": row(base)}, "refine": {"heldout": row(refine)},
                "student": {"heldout": row(student)}}

    table = cfg.report[0]
    held = "\n".join(ablation_tables(cfg, evals(0.3, 0.2, 0.1), [table]))
    assert "Base 0.3000, refine 0.2000" in held and "the expected order holds" in held
    assert "| Base | all | 0.1500 | - | - | 10.0 |" in held  # MAE in millimetres
    broken = "\n".join(ablation_tables(cfg, evals(0.3, 0.1, 0.2), [table]))
    assert "does NOT hold" in broken
    best = "\n".join(ablation_tables(cfg, evals(0.3, 0.1, 0.2), [{**table, "check": "best:student"}]))
    assert "best is refine (expected +Trim+Refine)" in best


@pytest.mark.slow  # two torchrun launches of two ranks each: minutes on a busy 2-core machine
def test_check_training_runs_one_ddp_step_per_stage(tmp_path, capsys):
    """--check-training: one real step of teacher and student, the student on 2 torchrun ranks."""
    d = _tiny(tmp_path / "never")
    d["nproc_per_node"] = 2
    path = _write(tmp_path, d)
    out = tmp_path / "check"
    assert main(["pipeline", "--config", str(path), "--check-training", str(out), "--check-procs", "2"]) == 0
    res = json.loads((out / "check-teacher-student.json").read_text())
    assert [(s["stage"], s["ranks"], s["exit"]) for s in res["stages"]] == [("teacher", 2, 0), ("student", 2, 0)]
    assert all(s["loss"] is not None for s in res["stages"]) and (out / "student" / "last.pt").is_file()
    assert "torch.distributed.run" in (out / "check.log").read_text()
    assert not (tmp_path / "never").exists()  # the config's own outputs are untouched
    assert "student: optigeo-ti8, 2 rank(s) (config: 2)" in capsys.readouterr().out


def test_verify_card_reproduces_and_catches_a_changed_metric(tmp_path, ramp_onnx):
    """verify_card regenerates the check split and re-evaluates the file: the card it was made
    from passes; a card whose metric was edited fails naming the metric."""
    onnx = ramp_onnx(tmp_path / "m.onnx", "metric")
    gen = {**GEN, "frames": 2, "label": "truth", "seed": 1500000000}
    assert run_inline(["gen-data", "--out", str(tmp_path / "d"), *flag_args(gen)], tmp_path / "log") == 0
    assert run_inline(["eval", "--model", str(onnx), "--data", str(tmp_path / "d"), "--json",
                       str(tmp_path / "e.json")], tmp_path / "log") == 0
    summary = json.loads((tmp_path / "e.json").read_text())["summary"]
    assert summary["all"]["frames"] == 2
    card = tmp_path / "card.json"
    card.write_text(json.dumps({"check": {"gen_data": gen, "eval_args": {}, "summary": summary}}))
    assert verify_card(card, onnx, tmp_path / "v1", run_inline) == []
    summary["all"]["abs_rel"] += 0.01
    card.write_text(json.dumps({"check": {"gen_data": gen, "eval_args": {}, "summary": summary}}))
    bad = verify_card(card, onnx, tmp_path / "v2", run_inline)
    assert len(bad) == 1 and bad[0].startswith("all.abs_rel: card")


def test_report_says_whether_the_student_beats_the_sensor(tmp_path):
    from experiments.pipeline.report import _against_sensor
    from experiments.pipeline.steps import Step

    ev = Step("eval", "eval", {"splits": ["glass", "tabletop"], "models": ["student", "sensor"]}, [])
    ev.folder = tmp_path
    for split, student, sensor in (("glass", 0.47, 0.83), ("tabletop", 0.54, 0.13)):
        for model, v in (("student", student), ("sensor", sensor)):
            (tmp_path / f"{split}__{model}.json").write_text(json.dumps({"summary": {"transparent": {"abs_rel": v}}}))
    lines = "\n".join(_against_sensor(ev))
    assert "**glass**: transparent AbsRel student 0.4700, raw sensor 0.8300 (0.57x): the student beats" in lines
    assert "**tabletop**: transparent AbsRel student 0.5400, raw sensor 0.1300 (4.15x): the student does NOT" in lines


def _parent(folder: Path) -> dict:
    """A parent file (the tiny model exported) and a card naming it, as a shipped student has."""
    from optigeo.atomic import file_sha256
    from optigeo.export import ExportConfig, export_onnx
    from optigeo.models import build_model

    torch.manual_seed(0)
    onnx = folder / "parent.onnx"
    export_onnx(build_model(TRAIN["model"], **TRAIN["model_overrides"]), onnx, ExportConfig(tokens=24, aspect=1.5))
    sha = file_sha256(onnx)
    card = {"model": TRAIN["model"], "model_overrides": TRAIN["model_overrides"], "onnx": {"sha256": sha},
            "pipeline": {"name": "tiny", "command": "optigeo pipeline --config tiny.json"}}
    (folder / "parent.card.json").write_text(json.dumps(card))
    return {"onnx": str(onnx), "card": str(folder / "parent.card.json"), "sha256": sha}


def _with_parent(tmp_path: Path) -> dict:
    d = {k: v for k, v in _tiny(tmp_path / "p").items()
         if k not in ("teacher", "rehab", "student", "ablations", "label_quality", "report")}
    d["data"] = {k: v for k, v in d["data"].items() if k in ("synthetic", "heldout")}
    d["eval"] = {**d["eval"], "models": ["student", "student-metric", "sensor"]}
    d["parent"] = _parent(tmp_path)
    d["finetune"] = {"data": ["synthetic"], "train": {**TRAIN, "freeze_norm": True}}
    return d


def test_a_parent_file_is_fine_tuned_evaluated_and_shipped_with_its_card(tmp_path):
    """A config with a parent (a shipped ONNX) runs no teacher: its stage starts from the
    file, the nav check has a row for the parent, and the card carries the parent's card."""
    d = _with_parent(tmp_path)
    out = Path(d["out"])
    result = run_pipeline(parse_config(d), runner=run_inline, say=lambda s: None)
    assert [s["name"] for s in result["steps"]] == ["data-synthetic", "data-heldout", "eval", "finetune",
                                                  "export-finetune", "eval-finetune", "nav-check"]
    steps = {s.name: s for s in build_steps(parse_config(d), out.resolve())}
    assert steps["finetune"].train["init"] == str(Path(d["parent"]["onnx"]).resolve())
    assert sorted(p.name for p in steps["nav-check"].folder.glob("*.json")) == [
        "finetune.json", "parent.json", "sensor.json", "stage.json"]
    card = json.loads((steps["export-finetune"].folder / "card.json").read_text())
    assert card["parent"]["sha256"] == d["parent"]["sha256"] and card["parent"]["card"]["pipeline"]["name"] == "tiny"
    assert "teacher" not in card and card["metrics"]["heldout"]["sensor"] is not None
    assert set(card["nav_check"]) == {"data", "sensor", "parent", "finetune"}
    md = (steps["export-finetune"].folder / "MODEL_CARD.md").read_text()
    assert "from the parent" in md and "optigeo pipeline --config tiny.json   # the parent" in md
    assert "| the parent (`" in (out / "report.md").read_text()
    shipped_dir = tmp_path / "models"
    assert main(["pipeline", "--config", str(_write(tmp_path, d)), "--report", "--ship", str(shipped_dir)]) == 0
    assert (shipped_dir / "optigeo-student.onnx").read_bytes() == (steps["export-finetune"].folder
                                                                   / "student.onnx").read_bytes()


@pytest.mark.parametrize("edit,match", [
    (lambda d: d["parent"].update(sha256="0" * 64), "the file is not the parent"),
    (lambda d: d.update(teacher=TINY["teacher"]), "has no"),
    (lambda d: d.pop("finetune"), "finetune is required"),
    (lambda d: d["finetune"]["train"].pop("freeze_norm"), "freeze_norm must be true"),
    (lambda d: d["finetune"].update(data=["rehab"]), "must name some of"),
    (lambda d: d["finetune"]["train"].update(model="optigeo-r18"), "must be the parent's"),
    (lambda d: d["eval"].update(models=["teacher"]), "models some of"),
    (lambda d: d["parent"].update(onnx="nope.onnx"), "is not a file"),
])
def test_bad_parent_config_refused(tmp_path, edit, match):
    d = _with_parent(tmp_path)
    edit(d)
    with pytest.raises(ValueError, match=match):
        parse_config(d)
