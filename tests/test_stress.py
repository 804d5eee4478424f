"""Stress sweeps: the grid syntax, bad input before anything runs, a real sweep, a killed sweep resumed."""

import csv
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiments.cli import main
from experiments.stress.grid import nav_keys, parse_params, parse_values, sensor_fields
from experiments.stress.plot import pooled
from experiments.stress.sources import Source, parse_sources
from experiments.stress.sweep import SweepConfig, validate
from experiments.study.runner import read_log, run_study
from experiments.study.stats import wilson_interval
from experiments.study.trial import OUTCOMES
from planners.config import DEFAULT_NAV_PROFILE as PROFILE

ROOT = Path(__file__).resolve().parents[1]
# A small, fast sweep: 3 cells x 2 sources x 1 trial on the partition, 8 s per trial.
SMALL = ["--param", "glass_leak_prob=0:1:3", "--sources", "sensor,oracle", "--scenes", "glass_partition",
         "--trials", "1", "--time-limit", "8"]


def small_config() -> SweepConfig:
    return SweepConfig(params=parse_params(["glass_leak_prob=0:1:3"], "d435", PROFILE),
                       sources=parse_sources("sensor,oracle"), scenes=("glass_partition",), trials=1,
                       time_limit=8.0, nav_profile=PROFILE)


def test_ranges_and_lists():
    assert parse_values("0:1:5", "x") == (0.0, 0.25, 0.5, 0.75, 1.0)
    assert parse_values("0:1:6", "x") == (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)  # no 0.6000000000000001
    assert parse_values("1:0:3", "x") == (1.0, 0.5, 0.0)
    assert parse_values("0.5,1,2", "x") == (0.5, 1.0, 2.0)
    assert parse_values("true,false", "x") == (True, False)


def test_names_resolve_to_sensor_fields_and_navigation_keys():
    params = parse_params(["glass_leak_prob=0,1", "costmap.inflation_radius=0.5,0.7", "xy_goal_tolerance=0.3",
                           "sensor.flying_prob=0.1"], "d435", PROFILE)
    assert [(p.target, p.key) for p in params] == [("sensor", "glass_leak_prob"), ("nav", "costmap.inflation_radius"),
                                                   ("nav", "xy_goal_tolerance"), ("sensor", "flying_prob")]
    assert parse_params(["spp=4,8"], "d435-pbr", PROFILE)[0].target == "sensor"  # physically based preset
    assert "glass_leak_prob" in sensor_fields("d435") and "spp" in sensor_fields("d435-pbr")
    assert "costmap.inflation_radius" in nav_keys(PROFILE) and "inflation_radius" in nav_keys(PROFILE)


def test_every_cell_reaches_its_trial_config():
    cfg = SweepConfig(params=parse_params(["glass_leak_prob=0.2,0.9", "inflation_radius=0.5,0.8"], "d435",
                                          PROFILE), sources=parse_sources("sensor"), nav_profile=PROFILE)
    validate(cfg)
    cells = cfg.cells()
    assert [c.name for c in cells] == [f"glass_leak_prob={a},inflation_radius={b}"
                                       for a in ("0.2", "0.9") for b in ("0.5", "0.8")]
    trial = cfg.study(cells[3].values).trial
    assert trial.sensor_config().glass_leak_prob == 0.9
    assert trial.nav.costmap.inflation_radius == 0.8


def test_sources_are_labels_or_label_equals_spec():
    sources = parse_sources("sensor, oracle=sensor2,student")
    assert [s.label for s in sources] == ["sensor", "oracle", "student"]
    assert sources[1].spec == "sensor2" and sources[2].spec == f"student:{ROOT / 'models' / 'optigeo-student.onnx'}"
    # a spec with its own '=' is its own label; LABEL=SPEC still names it
    assert parse_sources("oracle:scale=0.9,short=oracle:scale=0.8") == (
        Source("oracle:scale=0.9", "oracle:scale=0.9"), Source("short", "oracle:scale=0.8"))
    for text, message in (("", "comma-separated"), ("sensor,,oracle", "without empty items"),
                          ("oracle=", "LABEL=SPEC"), ("sensor,sensor", "given twice"),
                          ("sensor,oracle=sensor", "both run 'sensor'")):
        with pytest.raises(ValueError, match=message):
            parse_sources(text)


def test_names_and_booleans_are_swept_as_lists_and_checked_by_the_config():
    params = parse_params(["kind=stereo,tof", "occlusion_holes=true,false"], "d435", PROFILE)
    assert [p.values for p in params] == [("stereo", "tof"), (True, False)]
    cfg = SweepConfig(params=params, sources=parse_sources("sensor"))
    validate(cfg)
    assert cfg.study(("tof", False)).trial.sensor_config().kind == "tof"
    assert [c.name for c in cfg.cells()][1] == "kind=stereo,occlusion_holes=false"
    bad = SweepConfig(params=parse_params(["kind=stereo,lidar"], "d435", PROFILE), sources=parse_sources("sensor"))
    with pytest.raises(ValueError, match="kind=lidar.*expected one of"):
        validate(bad)


def test_plot_pools_the_other_parameters():
    params = parse_params(["glass_leak_prob=0,1", "occlusion_holes=true,false"], "d435", PROFILE)
    rows = [{"glass_leak_prob": a, "occlusion_holes": b, "source": "sensor", "successes": k, "trials": 5}
            for (a, b), k in zip([(0.0, True), (0.0, False), (1.0, True), (1.0, False)], [1, 2, 3, 4])]
    assert pooled(rows, params[0], "sensor") == [(0.0, 3, 10), (1.0, 7, 10)]
    assert pooled(rows, params[1], "sensor") == [(0, 4, 10), (1, 6, 10)]  # booleans at positions, in order
    assert pooled(rows, params[0], "oracle") == []


@pytest.mark.parametrize("argv, message", [
    (["--param", "glass_leek_prob=0:1:3"], "(did you mean glass_leak_prob or "),
    (["--param", "glass_leek_prob=0:1:3"], "; sensor fields: kind, min_range"),
    (["--param", "glass_leek_prob=0:1:3"], "costmap.inflation_radius"),
    (["--param", "glass_leak_prob=0:1:0"], "count 0 must be at least 2"),
    (["--param", "glass_leak_prob=a:b"], "is not a:b:n"),
    (["--param", "glass_leak_prob=0:x:3"], "'x' is not a number"),
    (["--param", "glass_leak_prob=0.5:0.5:3"], "start and stop are equal"),
    (["--param", "glass_leak_prob="], "empty value list"),
    (["--param", "glass_leak_prob=0.1,,0.2"], "empty item"),
    (["--param", "glass_leak_prob=0.1,0.1"], "lists a value twice"),
    (["--param", "glass_leak_prob=0:1:3", "--param", "glass_leak_prob=1"], "given twice"),
    (["--param", "glass_leak_prob=0:1.5:3"], "glass_leak_prob=1.5 outside the allowed range"),
    (["--param", "inflation_radius=0.5,20"], "inflation_radius: 20.0 is outside the allowed range"),
    (["--param", "pixel_stride=1:2:3"], "must be an integer"),
    (["--param", "spp=4,8"], "not a parameter of sensor preset 'd435'"),
    (["--param", "glass_leak_prob=1", "--sources", "lidar"], "lidar"),
    (["--param", "glass_leak_prob=1", "--scenes", "glass_tunnel"], "glass_tunnel"),
    (["--param", "glass_leak_prob=1", "--trials", "0"], "trials"),
    ([], "at least one parameter"),
])
def test_bad_input_is_one_line_exit_2_and_creates_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "sweep"
    code = main(["stress", "--out", str(out)] + argv)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and message in err, err
    assert not out.exists()


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    """The SMALL sweep run once, uninterrupted."""
    out = tmp_path_factory.mktemp("stress") / "fresh"
    assert main(["stress", "--out", str(out)] + SMALL) == 0
    return out


def test_sweep_writes_one_row_per_cell_and_source(fresh):
    rows = list(csv.DictReader(io.StringIO((fresh / "sweep.csv").read_text())))
    assert [(r["glass_leak_prob"], r["source"]) for r in rows] == [
        (v, s) for v in ("0.0", "0.5", "1.0") for s in ("sensor", "oracle")]
    assert list(rows[0]) == ["glass_leak_prob", "source", "trials", "successes", "rate", "wilson_lo", "wilson_hi",
                             "spl", *OUTCOMES, "cell"]
    for r in rows:
        k, n = int(r["successes"]), int(r["trials"])
        assert n + int(r["error"]) == 1 and sum(int(r[o]) for o in OUTCOMES) == 1
        lo, hi = wilson_interval(k, n)
        assert (r["wilson_lo"], r["wilson_hi"], r["rate"]) == (f"{lo:.4f}", f"{hi:.4f}", f"{k / n:.4f}")
    assert (fresh / "sweep.png").stat().st_size > 10_000
    assert json.loads((fresh / "sweep.json").read_text())["cells"] == [
        "glass_leak_prob=0.0", "glass_leak_prob=0.5", "glass_leak_prob=1.0"]


def test_a_cell_is_the_study_of_its_config(fresh):
    cfg = small_config()
    cell = cfg.cells()[2]
    study = cfg.study(cell.values)
    assert dict(study.trial.sensor_overrides) == {"glass_leak_prob": 1.0}
    logged = json.loads((fresh / "cells" / cell.name / "results.json").read_text())["trials"]
    assert logged == run_study(study, fresh.parent / "direct", progress=False)["trials"]


def test_existing_sweep_needs_resume_or_force(fresh, capsys):
    before = (fresh / "sweep.csv").read_bytes()
    assert main(["stress", "--out", str(fresh)] + SMALL) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["stress", "--out", str(fresh), "--resume"] + SMALL[:-1] + ["9"]) == 2  # other time limit
    assert "time_limit" in capsys.readouterr().err
    assert (fresh / "sweep.csv").read_bytes() == before


def test_killed_sweep_resumes_without_redoing_or_losing_a_cell(fresh, tmp_path):
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "experiments.cli", "stress", "--out", str(out)] + SMALL
    proc = subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    cells = [c.name for c in small_config().cells()]
    first, second = out / "cells" / cells[0], out / "cells" / cells[1]
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None and not read_log(second / "trials.jsonl"):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done_first = (first / "trials.jsonl").read_bytes()
    mtime_first = (first / "results.json").stat().st_mtime_ns
    logged_second = read_log(second / "trials.jsonl")
    assert len(logged_second) == 1 and not (second / "results.json").exists(), "kill the sweep inside cell 2"
    assert subprocess.run(cmd + ["--resume"], env=env, cwd=ROOT, capture_output=True).returncode == 0
    assert (first / "trials.jsonl").read_bytes() == done_first, "the finished cell was not redone"
    assert (first / "results.json").stat().st_mtime_ns == mtime_first
    resumed_second = read_log(second / "trials.jsonl")
    assert resumed_second[:1] == logged_second and len(resumed_second) == 2, "no trial lost or run twice"
    assert (out / "sweep.csv").read_text() == (fresh / "sweep.csv").read_text()

