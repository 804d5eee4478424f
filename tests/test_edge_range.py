"""`optigeo calibrate-range`: glass returns binned by range, the edge fading seen in
that table, bad input, and the command end to end with the physically based sensor."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from experiments.calibration.edge_range import DEPTH_BINS, View, format_table, parametric_depths, return_table
from sim.sensors import sensor_config
from sim.sensors.synthetic import region_frame


def _synthetic_views() -> list[View]:
    """A pane in front of a wall 3 m behind it, at one glass depth per bin beyond 1.3 m."""
    from scipy.ndimage import distance_transform_edt

    views = []
    for k, z in enumerate((0.8, 1.45, 1.8, 2.2, 2.7, 3.5)):
        frame = region_frame(z + 3.0, z, "transparent")
        glass = frame.mask("transparent")
        views.append(View("glass_door", k, z, frame, np.zeros(int(glass.sum()), np.float32), glass,
                          np.digitize(frame.depth[glass], DEPTH_BINS) - 1,
                          distance_transform_edt(glass)[glass] <= 4))
    return views


def test_return_table_counts_on_and_near_per_bin():
    views = _synthetic_views()[:2]
    depths = [np.where(v.edge, v.frame.depth[v.glass], 0.0).astype(np.float32) for v in views]
    table = return_table(views, depths)
    assert table[("glass_door", 0, "edge", "on")][0] == 100.0  # 0.8 m falls in 0.5-1.0
    assert table[("glass_door", 0, "interior", "near")][0] == 0.0
    assert table[("glass_door", 2, "edge", "on")][1] == int(views[1].edge.sum())  # 1.45 m in 1.3-1.6


def test_edge_fading_shows_in_the_range_table():
    views = _synthetic_views()
    plain = return_table(views, parametric_depths(sensor_config("d435", glass_edge_range=math.inf), views))
    faded = return_table(views, parametric_depths(sensor_config("d435"), views))  # fades from 1.3 m
    near_key, far_key = ("glass_door", 0, "edge", "on"), ("glass_door", 6, "edge", "on")  # 0.8 m, 3.5 m
    assert faded[near_key] == plain[near_key]  # nearer than the fading range: the same returns
    assert faded[far_key][0] < 0.5 * plain[far_key][0]
    text = format_table({"d435": plain, "faded": faded}, ["glass_door"])
    assert "(1) d435, (2) faded" in text and "3.0-4.0" in text


@pytest.mark.parametrize("kw,needle", [({"scenes": "tabletop_glassware"}, "not a study scene"),
                                       ({"seeds": 0}, "--seeds=0"),
                                       ({"against": "d435"}, "--against 'd435'"),
                                       ({"set": ["glass_edge_falloff=-1"]}, "glass_edge_falloff=-1.0 outside"),
                                       ({"set": ["glass_edge_rang=2"]}, "unknown SensorConfig field"),
                                       ({"against_set": ["glass_scater=0.1"]}, "unknown ActiveStereoConfig field")])
def test_calibrate_range_bad_input_writes_nothing(kw, needle, tmp_path, command_args):
    from experiments.commands.calibrate_range import run

    out = tmp_path / "out"
    with pytest.raises(ValueError, match=needle):
        run(command_args("experiments.commands.calibrate_range", out=str(out), **kw))
    assert not out.exists()


def test_calibrate_range_cli_exit_code(tmp_path, capsys):
    from experiments.cli import main

    assert main(["calibrate-range", "--seeds", "0", "--out", str(tmp_path / "o")]) == 2
    assert "--seeds=0" in capsys.readouterr().err


def test_calibrate_range_end_to_end(tmp_path, capsys, jit_variant, command_args):
    from experiments.commands.calibrate_range import run

    assert run(command_args("experiments.commands.calibrate_range", out=str(tmp_path), seeds=1, scenes="glass_door",
                            set=["glass_edge_range=inf"])) == 0
    out = capsys.readouterr().out
    assert "(1) d435-pbr, (2) d435, (3) glass_edge_range=inf" in out
    saved = json.loads((tmp_path / "calibrate_range.json").read_text())
    assert saved["views"] == 7 and set(saved["sensors"]) == {"d435-pbr", "d435", "glass_edge_range=inf"}
    assert saved["sensors"]["glass_edge_range=inf"]["config"]["glass_edge_range"] == "inf"
