"""Nothing a user owns is destroyed, statistics stay honest, every failure is named.

One test per class of the issue: output ownership at every --out of every command,
honest studies (broken sources, wall-clock limits, retries, changed models), and the
CLI's error boundary (one line and exit 2 for expected failures, a traceback for bugs).
"""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from experiments import cli
from experiments.cli import main
from experiments.io import MARKER, claim_output_dir, create_output_dir

ROOT = Path(__file__).resolve().parents[1]
CLEARGRASP = ROOT / "data" / "cleargrasp-real-d435"
OUT = "{out}"
QUICK_STUDY = ["--scenes", "glass_partition", "--trials", "1", "--time-limit", "2"]

# command -> argv that would run it (fast or not: an ownership refusal comes first); OUT is the output
OUTPUTS = {
    "render": ["render", "--world", "glass_door", "--size", "64x48", "--out", OUT],
    "demo": ["demo", "--trials", "1", "--out", OUT],
    "study": ["study", *QUICK_STUDY, "--sources", "oracle", "--out", OUT],
    "gen-targeted": ["gen-targeted", "--renderer", "mujoco", "--scenes", "1", "--size", "64x48", "--out", OUT],
    "gen-data": ["gen-data", "--frames", "1", "--size", "64x48", "--out", OUT],
    "calibrate-real --json": ["calibrate-real", "--source", "synthetic", "--scenes", "1", "--json", OUT],
    "calibrate-sensor": ["calibrate-sensor", "--seeds", "1", "--out", OUT],
    "calibrate-range": ["calibrate-range", "--seeds", "1", "--out", OUT],
    "calibrate-pbr": ["calibrate-pbr", "--sweep", "glass_scatter=0", "--seeds", "1", "--out", OUT],
    "train": ["train", "--config", str(ROOT / "experiments/configs/train_overfit.json"), "--steps", "1",
              "--out", OUT],
    "export": ["export", "no-such-checkpoint.pt", "--out", OUT],
    "eval --json": ["eval", "--model", "sensor", "--data", str(CLEARGRASP), "--json", OUT],
    "nav-check --json": ["nav-check", "--model", "sensor", "--data", str(CLEARGRASP), "--json", OUT],
    "worlds --xml": ["worlds", "--build", "glass_door", "--xml", OUT],
    "bench model --json": ["bench", "model", "--models", "optigeo-ti8", "--repeats", "1", "--json", OUT],
    "stress": ["stress", "--param", "glass_leak_prob=0,1", "--trials", "1", "--out", OUT],
    "regress": ["regress", "--out", OUT],
    "rl train": ["rl", "train", "--timesteps", "1", "--out", OUT],
    "rl eval": ["rl", "eval", "--policy", "random", "--trials", "1", "--out", OUT],
    "rehab": ["rehab", "--teacher", "no-such-teacher.pt", "--data", str(CLEARGRASP), "--out", OUT],
}
# Another helper's command that does not claim its output yet (strict: once it does, the
# xfail fails and the entry goes)
PENDING: dict[str, str] = {}
# Would run for minutes on a user's folder before failing; skipped until it claims its --out
SKIPPED: dict[str, str] = {}
OUTPUT_FLAGS = ("--out", "--json", "--xml")


def _user_folder(root: Path) -> dict[str, bytes]:
    (root / "chapter").mkdir(parents=True)
    files = {"thesis.tex": b"\\chapter{Glass}\n", "chapter/fig.png": bytes(range(256)), "results.json": b"{}"}
    for name, data in files.items():
        (root / name).write_bytes(data)
    return files


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _params():
    for name in OUTPUTS:
        marks = [pytest.mark.xfail(strict=True, reason=PENDING[name])] if name in PENDING else []
        if name in SKIPPED:
            marks = [pytest.mark.skip(reason=SKIPPED[name])]
        yield pytest.param(name, marks=marks, id=name)


def _command_parser(argv: list[str]) -> argparse.ArgumentParser:
    """The (sub)parser of the command `argv` starts with."""
    parser = cli.build_parser()
    for word in argv:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs or word not in subs[0].choices:
            break
        parser = subs[0].choices[word]
    return parser


def _has_force(argv: list[str]) -> bool:
    return any("--force" in a.option_strings for a in _command_parser(argv)._actions)


@pytest.mark.parametrize("name", list(_params()))
def test_no_command_overwrites_a_user_folder_or_file(name, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # relative defaults (runs/...) land here, never in the repository
    user = tmp_path / "user"
    files = _user_folder(user)
    blocker = tmp_path / "notes.txt"
    blocker.write_bytes(b"my notes\n")
    before = sorted(p.name for p in tmp_path.iterdir())
    argv = OUTPUTS[name]
    for target in (user, blocker, blocker / "sub"):
        for extra in ([], ["--force"]) if _has_force(argv) else ([],):
            code = main([a.replace(OUT, str(target)) for a in argv] + extra)
            err = capsys.readouterr().err.strip()
            assert code == 2, f"{name} -> {target} {extra}: exit {code}: {err}"
            assert len(err.splitlines()) == 1 and (str(target) in err or target.name in err), err
            assert _snapshot(user) == files and blocker.read_bytes() == b"my notes\n"
            assert sorted(p.name for p in tmp_path.iterdir()) == before, "nothing new beside them"


def test_every_command_with_an_output_is_covered():
    parser = cli.build_parser()

    def walk(p: argparse.ArgumentParser, prefix: str):
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub_name, sub in action.choices.items():
                    yield from walk(sub, f"{prefix} {sub_name}".strip())
            elif set(action.option_strings) & set(OUTPUT_FLAGS):
                yield prefix, action.option_strings[0]

    for command, flag in walk(parser, ""):
        assert command in OUTPUTS or f"{command} {flag}" in OUTPUTS, f"{command} {flag} has no ownership test"


def test_claim_refuses_and_creates_nothing(tmp_path):
    for bad in ("", "   "):
        with pytest.raises(ValueError, match="empty"):
            claim_output_dir(bad, "render")
    out = tmp_path / "a" / "b"
    assert claim_output_dir(out, "study") == out.resolve()
    assert not (tmp_path / "a").exists(), "claiming creates nothing, parents included"
    create_output_dir(out, "study")
    assert json.loads((out / MARKER).read_text()) == {"command": "study"}
    (out / "trials.jsonl").write_text("")
    with pytest.raises(ValueError, match="holds the output of `optigeo study`"):
        claim_output_dir(out, "render")
    with pytest.raises(ValueError, match="--resume to continue it or --force"):
        claim_output_dir(out, "study", resumable=True)
    assert claim_output_dir(out, "study", resume=True) == claim_output_dir(out, "study", force=True)


def test_force_replaces_only_what_the_command_wrote(tmp_path, capsys):
    frame = tmp_path / "frame"
    args = ["render", "--world", "glass_door", "--size", "64x48", "--out", str(frame)]
    assert main(args) == 0
    first = _snapshot(frame)
    assert main(args + ["--seed", "1"]) == 2 and "--force" in capsys.readouterr().err
    assert _snapshot(frame) == first
    assert main(args + ["--seed", "1", "--force"]) == 0 and _snapshot(frame) != first
    (frame / "my_notes.txt").write_text("mine")  # a frame folder is replaced whole: refuse even with --force
    assert main(args + ["--force"]) == 2 and "my_notes.txt" in capsys.readouterr().err
    assert (frame / "my_notes.txt").read_text() == "mine"

    study = tmp_path / "study"
    args = ["study", *QUICK_STUDY, "--sources", "oracle", "--out", str(study)]
    assert main(args) == 0
    (study / "notes.md").write_text("my analysis")
    assert main(args) == 2 and "--resume" in capsys.readouterr().err
    assert main(args + ["--force", "--sources", "sensor"]) == 0
    assert (study / "notes.md").read_text() == "my analysis"
    assert {r["source"] for r in json.loads((study / "results.json").read_text())["trials"]} == {"sensor"}


# ------------------------------------------------------------------ honest studies

MODULE = '''
import os, time
import numpy as np
FLAG = {flag!r}

def broken_until_flag_removed(rgb, K):
    if os.path.exists(FLAG):
        return np.full(rgb.shape[:2], np.nan, np.float32)  # a dead model: nothing valid
    return np.full(rgb.shape[:2], 3.0, np.float32)

def hang(rgb, K):
    time.sleep(3600)

def crash(rgb, K):
    os.abort()  # a native library taking the process down
'''


@pytest.fixture
def user_sources(tmp_path, monkeypatch):
    flag = tmp_path / "broken.flag"
    flag.write_text("")
    (tmp_path / "h1_user_sources.py").write_text(textwrap.dedent(MODULE.format(flag=str(flag))))
    (tmp_path / "h1_bad_import.py").write_text("raise RuntimeError('no GPU here')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    for name in ("h1_user_sources", "h1_bad_import"):
        sys.modules.pop(name, None)


def test_a_broken_source_is_an_error_retried_on_resume(user_sources, tmp_path, capsys):
    out = tmp_path / "s"
    args = ["study", *QUICK_STUDY, "--sources", "custom:h1_user_sources:broken_until_flag_removed,oracle",
            "--out", str(out)]
    assert main(args) == 1, "errored trials: non-zero exit"
    assert "errored" in capsys.readouterr().err
    res = json.loads((out / "results.json").read_text())
    bad = next(t for t in res["trials"] if t["source"].startswith("custom"))
    assert bad["outcome"] == "error" and bad["collided_with"] is None
    assert bad["detail"].startswith("depth source custom:h1_user_sources:broken_until_flag_removed: only 0.0%")
    assert "NaN 100.0%" in bad["detail"] and "\n" not in bad["detail"]
    s = res["sources"]["custom:h1_user_sources:broken_until_flag_removed"]
    assert s["trials"] == 0 and s["errors"] == 1 and s["success_rate"] is None, "an error is not a failure"
    assert res["sources"]["oracle"]["trials"] == 1 and res["errors"] == 1
    assert "Incomplete: 1 of 2 trials errored" in (out / "report.md").read_text()
    assert main(args + ["--resume", "--allow-errors"]) == 0  # still broken; allowed
    (user_sources / "broken.flag").unlink()  # the fault is gone; the module file is unchanged
    assert main(args + ["--resume"]) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["errors"] == 0 and {t["outcome"] for t in res["trials"]} <= {"success", "timeout", "gave_up"}
    rows = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and all(r["outcome"] != "error" for r in rows), "the retried error left the log"


def test_resume_refuses_a_changed_model_or_module(user_sources, tmp_path, capsys):
    import onnx

    (user_sources / "broken.flag").unlink()
    model = tmp_path / "student.onnx"
    model.write_bytes((ROOT / "models" / "optigeo-student.onnx").read_bytes())
    out = tmp_path / "s"
    args = ["study", *QUICK_STUDY, "--sources", f"student:{model},custom:h1_user_sources:broken_until_flag_removed",
            "--out", str(out)]
    assert main(args) == 0
    capsys.readouterr()
    setup = json.loads((out / "study_setup.json").read_text())["sources"]
    assert setup[f"student:{model}"]["sha256"] and setup["custom:h1_user_sources:broken_until_flag_removed"]["sha256"]
    proto = onnx.load(str(model))
    proto.metadata_props.add(key="retrained", value="yes")  # another model under the same file name
    onnx.save(proto, str(model))
    assert main(args + ["--resume", "--trials", "2"]) == 2
    err = capsys.readouterr().err
    assert "changed" in err and f"student:{model}" in err and len(err.strip().splitlines()) == 1
    model.write_bytes((ROOT / "models" / "optigeo-student.onnx").read_bytes())
    module = user_sources / "h1_user_sources.py"
    module.write_text(module.read_text() + "\n# retrained\n")
    assert main(args + ["--resume", "--trials", "2"]) == 2 and "h1_user_sources" in capsys.readouterr().err
    assert len(json.loads((out / "results.json").read_text())["trials"]) == 2, "nothing ran"


def test_a_hanging_or_crashing_source_is_an_error_and_the_study_goes_on(user_sources, tmp_path):
    out = tmp_path / "s"
    t0 = time.monotonic()
    code = main(["study", *QUICK_STUDY, "--sources", "custom:h1_user_sources:hang,custom:h1_user_sources:crash,oracle",
                 "--trial-timeout", "20", "--out", str(out)])
    assert code == 1 and time.monotonic() - t0 < 180
    res = json.loads((out / "results.json").read_text())
    hung, crashed, oracle = res["trials"]
    assert hung["outcome"] == "error" and "wall-clock limit of 20 s" in hung["detail"]
    assert crashed["outcome"] == "error" and "worker process died (exit code -6)" in crashed["detail"]
    assert oracle["outcome"] in ("success", "timeout"), "the study went on"


# ------------------------------------------------------------------ one error boundary

def _one_line_exit_2(capsys, argv, *needles):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, f"exit {code}: {err}"
    for n in needles:
        assert n in err, err
    return err


def test_expected_failures_are_one_line_naming_the_file_or_argument(user_sources, tmp_path, capsys):
    out = tmp_path / "o"
    _one_line_exit_2(capsys, ["study", "--sources", "custom:h1_bad_import:fn", "--out", str(out)],
                     "h1_bad_import", "RuntimeError: no GPU here")
    _one_line_exit_2(capsys, ["render", "--world", "glass_door", "--set", "preset=3", "--out", str(out)],
                     "--set preset")
    _one_line_exit_2(capsys, ["render", "--world", "glass_door", "--out", ""], "empty")
    _one_line_exit_2(capsys, ["study", "--out", ""], "empty")
    _one_line_exit_2(capsys, ["eval", "--model", "sensor", "--data", str(CLEARGRASP), "--limit", "0"], "--limit")
    _one_line_exit_2(capsys, ["study", "--out", str(out), "--controller", "ppo:/nowhere/policy.zip"], "policy")
    assert not out.exists()


def test_corrupt_files_are_named(tmp_path, capsys):
    from optigeo import frames

    K = np.array([[40.0, 0, 32], [0, 40.0, 24], [0, 0, 1]])
    for i in range(2):
        frames.write_frame(tmp_path / "ds" / f"f{i}", np.zeros((48, 64, 3), np.uint8),
                           np.full((48, 64), 2.0, np.float32), K, {}, sensor_depth=np.full((48, 64), 2.0, np.float32))
    (tmp_path / "ds" / "index.txt").write_text("f0\nf1\n")
    (tmp_path / "ds" / "f1" / "masks.npz").write_bytes(b"PK\x03\x04 not a zip")
    _one_line_exit_2(capsys, ["eval", "--model", "sensor", "--data", str(tmp_path / "ds")], "f1", "cannot be read")
    (tmp_path / "ds" / "f1" / "masks.npz").unlink()
    np.save(tmp_path / "ds" / "f1" / "depth.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    _one_line_exit_2(capsys, ["eval", "--model", "sensor", "--data", str(tmp_path / "ds")], "f1")


def test_a_checkpoint_whose_config_is_not_a_mapping(tmp_path, capsys):
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    from optigeo import checkpoint
    from optigeo.models import build_model

    path = checkpoint.save(tmp_path / "m.pt", build_model("optigeo-ti8"))
    payload = torch.load(path, weights_only=True)
    payload["model_config"] = ["not", "a", "mapping"]
    torch.save(payload, path)
    _one_line_exit_2(capsys, ["eval", "--model", str(path), "--data", str(CLEARGRASP)], str(path))
    _one_line_exit_2(capsys, ["export", str(path), "--out", str(tmp_path / "m.onnx")], str(path))
    assert not (tmp_path / "m.onnx").exists()


def test_a_real_bug_keeps_its_traceback(monkeypatch):
    from experiments.commands import worlds

    def buggy(args):
        return {}["no such key"]

    monkeypatch.setattr(worlds, "run", buggy)
    with pytest.raises(KeyError):
        main(["worlds"])


def test_a_missing_command_module_is_a_bug(monkeypatch):
    monkeypatch.setitem(cli.COMMANDS, "ghost", "experiments.commands.no_such_command")
    with pytest.raises(ModuleNotFoundError, match="no_such_command"):
        cli.build_parser()


def test_disk_errors_name_the_file():
    import errno

    err = OSError(errno.ENOSPC, "cannot write /x/results.json: No space left on device", "/x/results.json")
    assert cli._expected(err) and cli.error_line(err) == "cannot write /x/results.json: No space left on device"
    assert cli.error_line(PermissionError(errno.EACCES, "Permission denied", "/ro/a")) == "/ro/a: Permission denied"
    assert not cli._expected(OSError(errno.EBADF, "Bad file descriptor")), "no machine or user condition: a bug"
