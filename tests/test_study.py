"""The study: determinism, resume after a kill, bad input, old results formats."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiments.cli import main
from experiments.study.formats import RESULTS_FORMAT, load_results
from experiments.study.stats import wilson_interval
from experiments.study.runner import StudyConfig, read_log, run_study
from experiments.study.trial import LEGACY_GAVE_UP, TrialConfig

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


def test_a_format_1_give_up_is_read_as_gave_up(tmp_path):
    cfg = StudyConfig(scenes=("glass_partition",), trials=2, sources=("oracle",), trial=TrialConfig(time_limit=3.0))
    run_study(cfg, tmp_path, progress=False)
    log = tmp_path / "trials.jsonl"
    rows = read_log(log)
    assert [r["outcome"] for r in rows] == ["timeout", "timeout"]
    rows[0]["detail"] = LEGACY_GAVE_UP  # how format 1 logged a give-up
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    results = run_study(cfg, tmp_path, resume=True, progress=False)
    assert results["format"] == RESULTS_FORMAT == 2
    assert results["sources"]["oracle"]["outcomes"] == {"success": 0, "collision": 0, "timeout": 1, "gave_up": 1,
                                                        "error": 0}
    assert "| oracle | 0 | 0 | 1 | 1 | 0 |" in (tmp_path / "report.md").read_text()


SHIPPED = ROOT / "results" / "study"  # the 180-trial study of the README (results format 1)


def test_shipped_results_load_as_format_2():
    old = json.loads((SHIPPED / "results.json").read_text())
    assert "format" not in old and "goal_tolerance" in old["config"]["trial"]
    res = load_results(SHIPPED / "results.json")
    assert res["format"] == 2 and len(res["trials"]) == 180
    student = res["sources"]["student:models/legacy/optigeo-student-r18.onnx"]
    assert student["outcomes"] == {"success": 24, "collision": 20, "timeout": 0, "gave_up": 16, "error": 0}
    assert student["success"] == old["sources"]["student:models/legacy/optigeo-student-r18.onnx"]["success"]
    assert res["sources"]["sensor"]["ci95"] == old["sources"]["sensor"]["ci95"]
    assert res["config"]["trial"]["nav"]["xy_goal_tolerance"] == 0.25
    assert res["config"]["trial"]["nav_profile"] == "legacy"
    rows = read_log(SHIPPED / "trials.jsonl")
    assert sum(r["outcome"] == "gave_up" for r in rows) == 16 and len(rows) == 180


def test_shipped_study_resumes_and_reports_without_rerunning(tmp_path, monkeypatch):
    out = tmp_path / "study"
    shutil.copytree(SHIPPED, out)  # unmarked: a study from before output markers, adopted on --resume
    monkeypatch.chdir(ROOT)  # its student source is a path relative to the repository
    before = read_log(out / "trials.jsonl")
    cfg = StudyConfig(trials=2, sources=("sensor", "oracle", "student:models/legacy/optigeo-student-r18.onnx"),
                      trial=TrialConfig(nav_profile="legacy"))
    results = run_study(cfg, out, resume=True, progress=False)
    after = read_log(out / "trials.jsonl")
    assert after == before, "every trial was in the log: none ran again"
    assert results["format"] == 2 and len(results["trials"]) == 18
    assert results["sources"]["student:models/legacy/optigeo-student-r18.onnx"]["outcomes"]["gave_up"] == 1  # partition 1
    report = (out / "report.md").read_text()
    assert "| gave up |" in report and "| *OptiGeo (paper, real robot)* | 70% | 85% | 80% | 78.3% | | |" in report
    assert json.loads((out / ".optigeo-output.json").read_text()) == {"command": "study"}
    with pytest.raises(ValueError, match="different settings.*time_limit"):
        run_study(StudyConfig(trials=2, sources=cfg.sources, trial=TrialConfig(time_limit=60.0)), out,
                  resume=True, progress=False)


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
    (["--sensor-set", "glass_leak_prob=1.5"], "--sensor-set"),
    (["--sensor-set", "no_such_field=1"], "no_such_field"),
    (["--sensor-set", "preset=1"], "--sensor-set preset"),
    (["--scenes", "glass_door,glass_door"], "more than once"),
    (["--sources", "oracle,oracle"], "more than once"),
    (["--sources", "student,student:models/optigeo-student.onnx"], "the same source"),
    (["--sources", "student-aligned,student-aligned:models/optigeo-student.onnx"], "the same source"),
    (["--nav-profile", "nav9"], "--nav-profile"),
    (["--nav-set", "no_such_param=1"], "--nav-set"),
    (["--nav-set", "xy_goal_tolerance=-1"], "xy_goal_tolerance"),
    (["--controller", "dwb"], "--controller"),
    (["--trial-timeout", "0"], "trial_timeout"),
    (["--force", "--resume"], "exclude each other"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, argv, message, monkeypatch):
    monkeypatch.chdir(ROOT)
    code = main(["study", "--out", str(tmp_path / "s")] + argv)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and message in err, err
    assert not (tmp_path / "s").exists()


def test_bare_student_is_the_shipped_model(monkeypatch, tmp_path):
    from planners.depth_sources import parse_model_spec, source_identity

    monkeypatch.chdir(tmp_path)  # found from the repository too, not only from its root
    m = parse_model_spec("student")
    assert m.kind == "onnx" and Path(m.target).resolve() == ROOT / "models" / "optigeo-student.onnx"
    assert source_identity("student") == source_identity(f"student:{ROOT / 'models' / 'optigeo-student.onnx'}")


def test_training_seed_overlap_is_warned(tmp_path, capsys):
    from experiments.study.runner import training_seed_overlap

    assert training_seed_overlap(StudyConfig(seed=0)) is None
    assert "1000000-1000019" in training_seed_overlap(StudyConfig(seed=10))  # the shipped student's worlds
    assert "gen-targeted" in training_seed_overlap(StudyConfig(seed=20))
    assert "gen-data" in training_seed_overlap(StudyConfig(seed=10_000, trials=2))
    assert main(["study", "--out", str(tmp_path / "s"), "--seed", "10", "--sources", "lidar"]) == 2
    assert "overlap training worlds" not in capsys.readouterr().err  # bad input fails before any warning
    code = main(["study", "--out", str(tmp_path / "s"), "--seed", "10", "--scenes", "glass_partition",
                 "--trials", "1", "--sources", "oracle", "--time-limit", "2"])
    assert code == 0 and "overlap training worlds" in capsys.readouterr().err
    assert "overlap training worlds" in (tmp_path / "s" / "report.md").read_text()


def test_existing_log_needs_resume(tmp_path, capsys):
    out = tmp_path / "s"
    out.mkdir()
    (out / "trials.jsonl").write_text('{"scene": "x"}\n')
    assert main(["study", "--out", str(out), "--scenes", "glass_partition", "--trials", "1"]) == 2
    assert "non-empty folder" in capsys.readouterr().err
    for bad, message in (('{"scene": "x"}\n', "lacks ['trial', 'source', 'outcome']"), ("[1, 2]\n{}\n", "JSON object")):
        (out / "trials.jsonl").write_text(bad)
        assert main(["study", "--out", str(out), "--scenes", "glass_partition", "--trials", "1", "--resume"]) == 2
        err = capsys.readouterr().err
        assert message in err and "trials.jsonl:1" in err and len(err.strip().splitlines()) == 1, err
        assert (out / "trials.jsonl").read_text() == bad
    assert sorted(p.name for p in out.iterdir()) == ["trials.jsonl"]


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
    assert main(args) == 2  # an earlier study's folder: --resume or --force
    assert main(args + ["--force", "--nav-set", "costmap.pixel_stride=4"]) == 0  # starts over
    rows = read_log(out / "trials.jsonl")
    assert len(rows) == 1
    trial = json.loads((out / "results.json").read_text())["config"]["trial"]
    assert trial["nav_overrides"] == [["costmap.pixel_stride", 4.0]] and trial["nav"]["costmap"]["pixel_stride"] == 4
    assert main(args + ["--resume"]) == 2  # the navigation overrides are part of the setup
    assert main(args + ["--resume", "--nav-set", "pixel_stride=4"]) == 2  # the same value, named another way
    assert main(args + ["--resume", "--nav-set", "costmap.pixel_stride=4"]) == 0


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


def test_paper_rows_are_keyed_by_scene_name():
    from experiments.study.report import paper_rows

    rows = paper_rows(["glass_obstacles", "glass_door", "glass_partition"])
    assert rows[0] == "| *RealSense D435 (paper, real robot)* | 10% | 5% | 15% | 10.0% | | |"
    assert paper_rows(["glass_partition", "indoor_random"])[1] == "| *OptiGeo (paper, real robot)* | 85% |  |  | | |"
    assert paper_rows(["glass_obstacles_bare"]) == [] and paper_rows(["indoor_random", "glass_obstacles_bare",
                                                                      "tabletop_glassware"]) == []


def test_controllers_pick_the_local_controller_or_a_policy():
    from planners.config import LOCAL_CONTROLLERS

    for name in LOCAL_CONTROLLERS:
        assert TrialConfig(controller=name).nav.local_controller == name
    assert TrialConfig(controller="ppo:p.zip").policy_path == "p.zip" and TrialConfig().policy_path is None
    for bad in ("dwb", "ppo:", "rpp:x"):
        with pytest.raises(ValueError, match="controller"):
            TrialConfig(controller=bad)
    with pytest.raises(ValueError, match="differs from nav_profile"):
        TrialConfig(nav_overrides=(("xy_goal_tolerance", 0.5),), nav=TrialConfig().nav)
    from planners.config import nav_config

    other = nav_config(TrialConfig().nav_profile, {"xy_goal_tolerance": 0.4})
    assert TrialConfig(nav=other).nav_profile == "custom"  # a stack no profile makes is not filed under one
    assert TrialConfig(nav=TrialConfig().nav).nav_profile == TrialConfig().nav_profile


def test_a_missing_ray_is_refused_before_anything_is_written(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    out = tmp_path / "s"
    assert main(["study", "--scenes", "glass_partition", "--trials", "1", "--ray", "auto", "--out", str(out)]) == 2
    assert "ray extra" in capsys.readouterr().err and not out.exists()


def test_compare_finds_every_changed_trial(tmp_path, capsys):
    """`python -m experiments.study.compare`: the shipped trials match themselves; a changed
    field, a changed path and a trial missing from the reference are each reported."""
    from experiments.study.compare import main as compare

    shipped = ROOT / "results" / "study" / "trials.jsonl"
    assert compare([str(shipped), str(shipped)]) == 0
    assert "180 identical, 0 differ" in capsys.readouterr().out
    rows = [json.loads(x) for x in shipped.read_text().splitlines()]
    rows[0]["wall_s"] = 1e9  # how it ran: ignored
    rows[1]["outcome"] = "collision" if rows[1]["outcome"] != "collision" else "success"
    rows[2]["path"] = rows[2]["path"][:-1]
    rows[3]["trial"] = 999
    changed = tmp_path / "trials.jsonl"
    changed.write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert compare([str(changed), str(shipped)]) == 1
    out = capsys.readouterr().out
    assert "177 identical, 4 differ" in out and "outcome" in out and ": path" in out and "not in" in out
    first = tmp_path / "first.jsonl"
    first.write_text(shipped.read_text().splitlines()[0] + "\n")
    assert compare([str(first), str(shipped)]) == 1 and compare([str(first), str(shipped), "--subset"]) == 0


def test_mcnemar_exact_matches_the_binomial():
    from experiments.study.stats import mcnemar_exact

    assert mcnemar_exact(7, 3) == pytest.approx(2 * (1 + 10 + 45 + 120) / 1024)  # 0.34375
    assert mcnemar_exact(3, 7) == mcnemar_exact(7, 3) and mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(10, 0) == pytest.approx(2 / 1024) and mcnemar_exact(5, 5) == 1.0
    with pytest.raises(ValueError):
        mcnemar_exact(-1, 2)


def test_paired_counts_the_worlds_of_two_sources(tmp_path, capsys):
    """`python -m experiments.study.paired`: world by world on the shipped study; the same
    source against itself agrees on every world; a source the file lacks is named."""
    from experiments.study.paired import main as paired_main, paired

    shipped = ROOT / "results" / "study" / "trials.jsonl"
    rows = [json.loads(x) for x in shipped.read_text().splitlines()]
    sources = sorted({r["source"] for r in rows})
    table = paired(str(shipped), sources[0], sources[1])
    for scene, c in table.items():
        mine = [r for r in rows if scene in ("all", r["scene"])]
        ok = {(r["scene"], r["trial"]) for r in mine if r["source"] == sources[0] and r["outcome"] == "success"}
        other = {(r["scene"], r["trial"]) for r in mine if r["source"] == sources[1] and r["outcome"] == "success"}
        assert c["both"] == len(ok & other) and c["only_a"] == len(ok - other) and c["only_b"] == len(other - ok)
    same = paired(str(shipped), sources[0], sources[0])["all"]
    assert same["only_a"] == same["only_b"] == 0 and same["p"] == 1.0
    assert paired_main([str(shipped), sources[0], "nope"]) == 2
    assert "no trials of source 'nope'" in capsys.readouterr().err
    other = tmp_path / "other.jsonl"  # the second source's trials from a study of other worlds
    other.write_text("".join(json.dumps({**r, "seed": r["seed"] + 1}) + "\n"
                             for r in rows if r["source"] == sources[1]))
    first = tmp_path / "first.jsonl"
    first.write_text("".join(json.dumps(r) + "\n" for r in rows if r["source"] == sources[0]))
    assert paired(f"{first},{shipped}", sources[0], sources[1]) == table  # two files read as one
    assert paired_main([f"{first},{other}", sources[0], sources[1]]) == 2
    assert "pair studies of the same --seed" in capsys.readouterr().err


def test_one_model_as_is_and_aligned_are_two_sources(monkeypatch):
    """`student` and `student-aligned` of the same file are the metric and the sensor-anchored
    rows of one study; the same file twice under one name is refused above."""
    from experiments.study.setup import validate

    monkeypatch.chdir(ROOT)
    ids = validate(StudyConfig(scenes=("glass_door",), sources=("student", "student-aligned"), trials=1))
    assert set(ids) == {"student", "student-aligned"}
    assert ids["student"]["sha256"] == ids["student-aligned"]["sha256"]


def test_skipping_the_unread_sensor_changes_no_trial(monkeypatch):
    """The shipped student never reads the sensor, so its trials skip the sensor model; a
    trial that simulates it anyway (as a video does) is the same trial."""
    from experiments.study.episode import Episode
    from experiments.study.trial import TrialConfig

    monkeypatch.chdir(ROOT)
    runs = []
    for simulate in (None, True):
        ep = Episode("glass_door", 3, "student", TrialConfig(), simulate_sensor=simulate)
        poses, sensed = [], []
        for _ in range(20):
            depth, K, T = ep.perceive()
            if depth is not None:
                sensed.append(ep.last_observation.sensor_depth is not None)
            ep.advance(ep.navigate(depth, K, T))
            poses.append(ep.pose)
        ep.close()
        runs.append((poses, sensed))
    assert runs[0][0] == runs[1][0]
    assert not any(runs[0][1]) and all(runs[1][1])


def test_trace_follows_the_studys_trial():
    """The trace runs the study's trial (same outcome as run_trial); the oracle sees every
    glass pixel in range, and the pane it sees is marked."""
    import io

    from experiments.study.trace import trace
    from experiments.study.trial import TrialConfig, run_trial

    out = io.StringIO()
    outcome = trace("glass_door", 0, "oracle", out=out)
    assert outcome == run_trial("glass_door", 0, "oracle", TrialConfig()).outcome == "success"
    ticks = [line for line in out.getvalue().splitlines() if line.startswith("t=")]
    seen = [line.split("seen=")[1].split()[0] for line in ticks]
    assert ticks and set(seen) <= {"1.00", "nan"} and "1.00" in seen
    assert max(int(line.split("marked=")[1]) for line in ticks) > 0


@pytest.mark.parametrize("argv,message", [([], "expected"), (["glass_door", "x", "oracle"], "expected"),
                                          (["nowhere", "0", "oracle"], "unknown world 'nowhere'")])
def test_trace_bad_input_is_one_line_exit_2(argv, message, capsys):
    from experiments.study.trace import main as trace_main

    assert trace_main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
