"""`optigeo render` and `optigeo worlds`: the frame written, and bad input."""

import json
import os

import numpy as np
import pytest

from experiments.cli import main
from optigeo.frames import read_frame


def test_render_writes_a_complete_frame(tmp_path, capsys):
    out = tmp_path / "frame"
    assert main(["render", "--world", "glass_door", "--seed", "3", "--out", str(out), "--size", "212x120"]) == 0
    rec = read_frame(out)
    for name in ("rgb.png", "depth.npy", "sensor_depth.npy", "masks.npz", "meta.json", "world.xml", "preview.png"):
        assert (out / name).is_file(), name
    meta = rec.meta
    assert meta["world"] == "glass_door" and meta["seed"] == 3 and meta["renderer"] == "mujoco"
    assert meta["sensor"]["preset"] == "d435" and np.asarray(meta["T_world_cam"]).shape == (4, 4)
    assert rec.depth.shape == (120, 212) and rec.masks["transparent"].any()
    assert np.all(rec.sensor_depth >= 0) and np.all(np.isfinite(rec.sensor_depth))


def test_render_is_bit_identical_across_runs(tmp_path):
    for name in ("a", "b"):
        assert main(["render", "--world", "glass_partition", "--seed", "1", "--out", str(tmp_path / name),
                     "--size", "212x120"]) == 0
    for f in ("rgb.png", "depth.npy", "sensor_depth.npy"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    assert json.loads((tmp_path / "a" / "meta.json").read_text()) == json.loads((tmp_path / "b" / "meta.json").read_text())


@pytest.mark.parametrize("argv, message", [
    (["--world", "glass_tunnel"], "unknown world"),
    (["--world", "glass_door", "--sensor", "kinect9"], "unknown sensor preset"),
    (["--world", "glass_door", "--set", "subpixel_std=-1"], "subpixel_std"),
    (["--world", "glass_door", "--set", "glass_leak_prob=1.5"], "glass_leak_prob"),
    (["--world", "glass_door", "--size", "2000x240"], "width"),
    (["--world", "glass_door", "--size", "big"], "WIDTHxHEIGHT"),
    (["--world", "glass_door", "--seed", "-1"], "seed"),
])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, argv, message):
    out = tmp_path / "frame"
    assert main(["render", "--out", str(out)] + argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert not out.exists()
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir()), "no temporary leftovers"


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere")
def test_unwritable_output_dir(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    assert main(["render", "--world", "glass_door", "--out", str(locked / "frame")]) == 2
    assert "not writable" in capsys.readouterr().err


def test_output_path_that_is_a_file(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("keep me")
    assert main(["render", "--world", "glass_door", "--out", str(blocker / "frame")]) == 2
    assert "not a directory" in capsys.readouterr().err
    assert blocker.read_text() == "keep me"


def test_worlds_lists_one_line_each(capsys):
    assert main(["worlds"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    names = [line.split()[0] for line in lines]
    assert names == ["glass_door", "glass_partition", "glass_obstacles", "glass_obstacles_bare", "indoor_random",
                     "tabletop_glassware"]


@pytest.mark.parametrize("argv,message", [(["--set", "glass_edge_prb=0"], "unknown SensorConfig field"),
                                          (["--set", "glass_edge_prob=2"], "glass_edge_prob=2.0 outside"),
                                          (["--study", "--set", "glass_edge_prob=0"], "not to --study")])
def test_calibrate_real_overrides_are_checked(capsys, argv, message):
    assert main(["calibrate-real"] + argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_worlds_xml_is_loadable_and_overwritten_only_when_ours(tmp_path, capsys):
    import mujoco

    xml = tmp_path / "door.xml"
    args = ["worlds", "--build", "glass_door", "--xml", str(xml)]
    assert main(args) == 0
    model = mujoco.MjModel.from_xml_path(str(xml))  # the stamp is an XML comment
    assert model.ngeom > 0
    first = xml.read_bytes()
    assert main(args + ["--seed", "1"]) == 2 and "--force" in capsys.readouterr().err
    assert xml.read_bytes() == first
    assert main(args + ["--seed", "1", "--force"]) == 0 and xml.read_bytes() != first
    mine = tmp_path / "mine.xml"
    mine.write_text("<mujoco/>")
    assert main(["worlds", "--build", "glass_door", "--xml", str(mine), "--force"]) == 2
    assert "not written by" in capsys.readouterr().err and mine.read_text() == "<mujoco/>"


def test_rejected_render_creates_no_parent_folders(tmp_path):
    out = tmp_path / "a" / "b" / "frame"
    assert main(["render", "--world", "glass_tunnel", "--out", str(out)]) == 2
    assert main(["render", "--world", "glass_door", "--size", "big", "--out", str(out)]) == 2
    assert list(tmp_path.iterdir()) == []
