"""gen-data: sensor / truth labels with the truth kept beside them, seed ranges disjoint
from the study's, bit-identical reruns, leftovers cleaned, nothing created on bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from experiments.cli import main
from experiments.datagen.gen_data import HELDOUT_SEEDS, TRAINING_SEEDS, GenConfig, seed_split
from experiments.study.trial import trial_seed
from optigeo.frames import read_frame, read_index

REPO = Path(__file__).resolve().parents[1]
DRIVER = str(REPO / "models" / "legacy" / "optigeo-student-compact.onnx")  # a committed student
ARGS = ["--frames", "3", "--worlds", "glass_door", "--views-per-world", "3", "--size", "96x64"]


def _gen(out: Path, *extra: str) -> int:
    return main(["gen-data", "--out", str(out), *ARGS, *extra])


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def sets(tmp_path_factory):
    root = tmp_path_factory.mktemp("gen")
    assert _gen(root / "sensor", "--label", "sensor") == 0
    assert _gen(root / "truth") == 0  # the default label
    return root


def test_sensor_label_is_the_sensor_depth_and_truth_is_kept(sets):
    frames = read_index(sets / "sensor")
    assert len(frames) == 3
    info = json.loads((sets / "sensor" / "dataset.json").read_text())
    assert info["label_type"] == "sensor" and info["split"] == "train"
    leaks = 0
    for d in frames:
        rec = read_frame(d)
        assert rec.meta["label_type"] == "sensor"
        np.testing.assert_array_equal(rec.depth, rec.sensor_depth)   # the label is what the sensor saw
        truth = read_frame(sets / "truth" / d.relative_to(sets / "sensor"))
        np.testing.assert_array_equal(rec.depth_truth, truth.depth)  # the same world, the clean truth
        np.testing.assert_array_equal(rec.rgb, truth.rgb)
        glass = rec.masks["transparent"] & (rec.depth > 0)
        leaks += int((np.abs(rec.depth - rec.depth_truth)[glass] > 0.1).sum())
    assert leaks > 0  # biased exactly where glass is: the sensor sees through the door


def test_truth_label_is_the_rendered_truth(sets):
    for d in read_index(sets / "truth"):
        rec = read_frame(d)
        assert rec.meta["label_type"] == "synthetic"
        np.testing.assert_array_equal(rec.depth, rec.depth_truth)
        assert rec.sensor_depth is not None


def test_same_config_bit_identical_and_leftovers_cleaned(sets, tmp_path):
    out = tmp_path / "again"
    assert _gen(out, "--label", "sensor") == 0
    assert _files(out) == _files(sets / "sensor")
    # a killed run: one frame missing, temporaries of a frame and of a root file left behind
    import shutil

    shutil.rmtree(out / "frames" / "0000001")
    (out / "frames" / ".0000001.tmp-x1y2").mkdir()
    (out / "frames" / ".0000001.tmp-x1y2" / "depth.npy").write_bytes(b"half")
    (out / ".index.txt.abc123.tmp").write_bytes(b"half")
    assert _gen(out, "--label", "sensor") == 0
    assert _files(out) == _files(sets / "sensor")
    assert not list(out.rglob(".*tmp*"))


def test_refuses_other_config_and_user_folders(sets, tmp_path, capsys):
    before = _files(sets / "sensor")
    assert _gen(sets / "sensor") == 2  # label truth into a sensor-label set
    assert "another config" in capsys.readouterr().err
    assert _files(sets / "sensor") == before
    user = tmp_path / "thesis"
    user.mkdir()
    (user / "chapter1.tex").write_text("mine")
    assert _gen(user) == 2
    assert [p.name for p in user.iterdir()] == ["chapter1.tex"]


def test_robot_pose_is_the_study_robots_camera_mount(sets, tmp_path):
    from sim.robot import RobotConfig

    mount = RobotConfig()
    assert _gen(tmp_path / "robot", "--pose", "robot") == 0
    for d in read_index(tmp_path / "robot"):
        T = np.asarray(read_frame(d).meta["T_world_cam"])
        assert T[2, 3] == pytest.approx(mount.camera_z, abs=1e-9)
        forward = T[:3, 2]  # OpenCV z axis in the world: looks down by camera_pitch
        assert math.asin(-forward[2]) == pytest.approx(mount.camera_pitch, abs=1e-9)
    heights = [np.asarray(read_frame(d).meta["T_world_cam"])[2, 3] for d in read_index(sets / "truth")]
    assert len(set(heights)) == len(heights)  # the varied default draws a height per view
    # the default keeps the gen_config.json of sets made before --pose, so they still resume
    assert "pose" not in json.loads((sets / "truth" / "gen_config.json").read_text())
    assert json.loads((tmp_path / "robot" / "gen_config.json").read_text())["pose"] == "robot"


def test_approach_pose_stands_near_glass_and_faces_it(tmp_path):
    from scipy import ndimage

    from experiments.datagen.gen_data import APPROACH_RANGE
    from sim.robot import RobotConfig
    from worlds import build_world
    from worlds.static_map import footprint_map, glass_map

    assert _gen(tmp_path / "near", "--pose", "approach", "--worlds", "glass_partition", "--frames", "6",
                "--views-per-world", "6") == 0
    frames = [read_frame(d) for d in read_index(tmp_path / "near")]
    world = build_world("glass_partition", frames[0].meta["seed"])
    truth = footprint_map(world.model)
    glass = glass_map(world.model, truth).occupied
    to_glass = ndimage.distance_transform_edt(~glass) * truth.resolution
    for f in frames:
        T = np.asarray(f.meta["T_world_cam"])
        assert T[2, 3] == pytest.approx(RobotConfig().camera_z, abs=1e-9)
        row, col = truth.world_to_cell(T[0, 3], T[1, 3])
        assert to_glass[row, col] <= APPROACH_RANGE[1] + truth.resolution
        assert not truth.occupied[row, col]
    # facing glass: most views see a good share of it
    assert np.mean([f.masks["transparent"].mean() > 0.05 for f in frames]) >= 0.5


def test_visited_pose_is_where_the_drivers_own_trial_went(tmp_path):
    """--pose visited: every view is the camera pose of a perception tick of the driver's study
    trial in that world (run again here, bit for bit), on a tick with glass in marking range."""
    from experiments.study.trial import TrialConfig, run_trial

    assert _gen(tmp_path / "v", "--pose", "visited", "--driver", DRIVER, "--worlds", "glass_partition",
                "--frames", "4", "--views-per-world", "4") == 0
    frames = [read_frame(d) for d in read_index(tmp_path / "v")]
    seed = frames[0].meta["seed"]
    cfg = TrialConfig()
    ticks = []

    def on_frame(episode, depth):
        frame = episode.last_observation.frame
        if (frame.mask("transparent") & (frame.depth < cfg.nav.costmap.obstacle_max_range)).any():
            ticks.append(frame.T_world_cam.copy())

    run_trial("glass_partition", seed % 100_000, f"student:{DRIVER}", cfg, seed // 100_000, on_frame=on_frame)
    assert ticks and all(any(np.array_equal(np.asarray(f.meta["T_world_cam"]), T) for T in ticks) for f in frames)
    saved = json.loads((tmp_path / "v" / "gen_config.json").read_text())
    assert saved["driver"] == DRIVER and len(saved["driver_sha256"]) == 64


@pytest.mark.parametrize("bad,match", [(["--worlds", "nowhere"], "nowhere"), (["--sensor", "kinect9"], "kinect9"),
                                       (["--pose", "visited"], "driver"),
                                       (["--pose", "visited", "--driver", "nope.onnx"], "nope.onnx"),
                                       (["--driver", DRIVER], "goes with pose 'visited'"),
                                       (["--seed", "5"], "seed"), (["--frames", "0"], "frames"),
                                       (["--pose", "robot", "--worlds", "glass_door,tabletop_glassware"],
                                        "tabletop_glassware"),
                                       (["--pose", "approach", "--worlds", "tabletop_glassware"],
                                        "tabletop_glassware")])
def test_bad_input_creates_nothing(tmp_path, capsys, bad, match):
    out = tmp_path / "parent" / "out"
    argv = ["gen-data", "--out", str(out), "--frames", "2", "--size", "96x64", *bad]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert match in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "parent").exists()


def test_seed_ranges_disjoint_from_study_and_tests():
    assert TRAINING_SEEDS.stop <= HELDOUT_SEEDS.start
    # every study seed of a base seed < 10,000 (and any trial count < 100,000) is below
    assert trial_seed(9_999, 99_999) < TRAINING_SEEDS.start
    assert seed_split(TRAINING_SEEDS.start, 10) == "train" and seed_split(HELDOUT_SEEDS.start) == "heldout"
    with pytest.raises(ValueError, match="seed=999"):
        seed_split(999)
    with pytest.raises(ValueError, match="must lie in one range"):  # straddles the two ranges
        GenConfig(seed=TRAINING_SEEDS.stop - 1, frames=16, views_per_world=8)
    assert GenConfig().seed in TRAINING_SEEDS
