"""The study: determinism, resume after a kill, bad input."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiments.cli import main
from experiments.study.stats import wilson_interval
from experiments.study.runner import StudyConfig, read_log, run_study
from experiments.study.trial import GAVE_UP, TrialConfig

ROOT = Path(__file__).resolve().parents[1]
SMALL = dict(scenes=("glass_partition",), trials=2, sources=("sensor", "oracle"),
             trial=TrialConfig(time_limit=25.0))


def test_wilson_interval_matches_reference():
    lo, hi = wilson_interval(7, 50)
    assert round(lo, 3) == 0.070 and round(hi, 3) == 0.262
    assert wilson_interval(0, 20)[0] == 0.0 and wilson_interval(20, 20)[1] == 1.0


def test_same_study_twice_gives_identical_trials(tmp_path):
    a = run_study(StudyConfig(**SMALL), tmp_path / "a", progress=False)
    b = run_study(StudyConfig(**SMALL, workers=2), tmp_path / "b", progress=False)
    assert a["trials"] == b["trials"]
    assert len(a["trials"]) == 4
    assert {t["outcome"] for t in a["trials"]} <= {"success", "collision", "timeout"}
    for name in ("results.json", "trials.jsonl", "report.md", "success.png", "map_glass_partition.png"):
        assert (tmp_path / "a" / name).is_file(), name
    json.loads((tmp_path / "a" / "results.json").read_text())
    assert a["trial_git"] == [a["git"]]


def test_results_name_every_commit_that_ran_trials(tmp_path):
    cfg = StudyConfig(scenes=("glass_partition",), trials=1, sources=("oracle",), trial=TrialConfig(time_limit=5.0))
    first = run_study(cfg, tmp_path, progress=False)
    log = tmp_path / "trials.jsonl"
    rows = read_log(log)
    assert [r["git"] for r in rows] == [first["git"]]
    rows[0]["git"] = "0" * 40
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    resumed = run_study(StudyConfig(scenes=cfg.scenes, trials=2, sources=cfg.sources, trial=cfg.trial), tmp_path,
                        resume=True, progress=False)
    assert resumed["trial_git"] == sorted({"0" * 40, first["git"]})
    assert "`0000000000`" in (tmp_path / "report.md").read_text()


def test_report_counts_the_timeouts_where_the_navigator_gave_up(tmp_path):
    cfg = StudyConfig(scenes=("glass_partition",), trials=2, sources=("oracle",), trial=TrialConfig(time_limit=3.0))
    run_study(cfg, tmp_path, progress=False)
    log = tmp_path / "trials.jsonl"
    rows = read_log(log)
    assert [r["outcome"] for r in rows] == ["timeout", "timeout"]
    rows[0]["detail"] = GAVE_UP
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    run_study(cfg, tmp_path, resume=True, progress=False)
    assert "| oracle | 0 | 0 | 2 (1 gave up) | 0 |" in (tmp_path / "report.md").read_text()


def test_killed_study_resumes_to_the_same_results(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "experiments.cli", "study", "--scenes", "glass_partition", "--trials", "2",
           "--sources", "sensor,oracle", "--time-limit", "25", "--out", str(tmp_path / "k")]
    proc = subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    log = tmp_path / "k" / "trials.jsonl"
    deadline = time.time() + 240
    while time.time() < deadline and len(read_log(log)) < 1:
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done_before = read_log(log)
    assert 1 <= len(done_before) < 4, "kill the study midway"
    assert subprocess.run(cmd + ["--resume"], env=env, cwd=ROOT, capture_output=True).returncode == 0
    rows = read_log(log)
    keys = [(r["scene"], r["trial"], r["source"]) for r in rows]
    assert len(keys) == len(set(keys)) == 4, "no trial run twice"
    assert rows[: len(done_before)] == done_before
    resumed = json.loads((tmp_path / "k" / "results.json").read_text())["trials"]
    fresh = run_study(StudyConfig(**SMALL), tmp_path / "fresh", progress=False)["trials"]
    assert resumed == fresh


@pytest.mark.parametrize("argv, message", [
    (["--scenes", "glass_tunnel"], "unknown scene"),
    (["--sources", "lidar"], "lidar"),
    (["--trials", "0"], "trials"),
    (["--sources", "student:/nonexistent/model.onnx"], "model.onnx"),
    (["--sensor", "kinect9"], "kinect9"),
    (["--sensor-set", "glass_leak_prob=1.5"], "glass_leak_prob"),
    (["--sensor-set", "no_such_field=1"], "no_such_field"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, argv, message):
    code = main(["study", "--out", str(tmp_path / "s")] + argv)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and message in err, err
    assert not (tmp_path / "s" / "results.json").exists()


def test_existing_log_needs_resume(tmp_path):
    out = tmp_path / "s"
    out.mkdir()
    (out / "trials.jsonl").write_text('{"scene": "x"}\n')
    assert main(["study", "--out", str(out), "--scenes", "glass_partition", "--trials", "1"]) == 2
    assert (out / "trials.jsonl").read_text() == '{"scene": "x"}\n'


def test_sensor_overrides_reach_the_trial_sensor():
    cfg = TrialConfig(sensor_overrides=(("glass_edge_prob", 0.0), ("glass_leak_prob", 0.5)))
    sensor = cfg.sensor_config()
    assert (sensor.preset, sensor.glass_edge_prob, sensor.glass_leak_prob) == ("d435", 0.0, 0.5)


def test_resume_with_other_settings_is_refused(tmp_path):
    out = tmp_path / "s"
    args = ["study", "--out", str(out), "--scenes", "glass_partition", "--trials", "1", "--sources", "oracle",
            "--time-limit", "5"]
    assert main(args) == 0
    log = (out / "trials.jsonl").read_text()
    assert main(args + ["--resume", "--sensor-set", "glass_edge_prob=0"]) == 2
    assert main(args + ["--resume", "--time-limit", "6"]) == 2
    assert (out / "trials.jsonl").read_text() == log
    assert main(args + ["--resume", "--trials", "2"]) == 0  # more trials of the same setup is fine
    assert len(read_log(out / "trials.jsonl")) == 2


@pytest.mark.slow
def test_ray_cluster_gives_the_same_trials(tmp_path):
    pytest.importorskip("ray", reason="the ray extra is not installed")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    ray_bin = Path(sys.executable).parent / "ray"
    subprocess.run([str(ray_bin), "start", "--head", "--num-cpus=1", "--include-dashboard=false",
                    "--disable-usage-stats"], env=env, check=True, capture_output=True)
    try:
        args = ["study", "--scenes", "glass_partition", "--trials", "1", "--sources", "sensor,oracle",
                "--time-limit", "25"]
        assert main(args + ["--ray", "auto", "--out", str(tmp_path / "ray")]) == 0
    finally:
        subprocess.run([str(ray_bin), "stop"], env=env, capture_output=True)
    assert main(args + ["--out", str(tmp_path / "local")]) == 0
    ray_trials = json.loads((tmp_path / "ray" / "results.json").read_text())["trials"]
    local_trials = json.loads((tmp_path / "local" / "results.json").read_text())["trials"]
    assert ray_trials == local_trials


def test_bad_input_creates_no_output_folder(tmp_path):
    out = tmp_path / "s"
    assert main(["study", "--out", str(out), "--sensor", "d435-pbr", "--sensor-set", "glass_edge_prob=0"]) == 2
    assert not out.exists()
