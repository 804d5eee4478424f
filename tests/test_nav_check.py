"""`optigeo nav-check`: the costmap's marking rule applied to a depth source, open loop."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments.cli import main
from experiments.commands.nav_check import frame_counts, rates
from optigeo import frames
from planners.config import CostmapConfig

H, W = 60, 80
K = np.array([[60.0, 0, 40.0], [0, 60.0, 30.0], [0, 0, 1]])
CAM_Z = 0.30
# camera (x right, y down, z forward) -> world (x forward, y left, z up), camera 0.30 m up, pitch 0
T = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, CAM_Z], [0, 0, 0, 1]], dtype=np.float64)


def floor_and_wall(wall_x: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """z-depth of a floor and a wall wall_x ahead; the pixels that are wall."""
    v = np.arange(H)[:, None] + 0.5 - K[1, 2]
    with np.errstate(divide="ignore"):
        floor = np.where(v > 0, K[1, 1] * CAM_Z / v, np.inf)
    depth = np.broadcast_to(np.minimum(floor, wall_x), (H, W)).astype(np.float32)
    return depth, np.broadcast_to(floor > wall_x, (H, W))


def test_truth_marks_the_wall_and_not_the_floor():
    depth, wall = floor_and_wall()
    c = frame_counts(depth, depth, K, T, None, CostmapConfig())
    assert c["floor_px"] > 0 and c["obstacle_px"] > 0
    r = rates(c)
    assert r["phantom"] == 0.0 and r["recall"] == 1.0 and r["glass_recall"] is None


def test_a_floor_predicted_too_close_marks_phantoms():
    depth, wall = floor_and_wall()
    near = frame_counts(depth * 0.8, depth, K, T, None, CostmapConfig())   # 0.06 m up: over the 0.05 band floor
    slight = frame_counts(depth * 0.9, depth, K, T, None, CostmapConfig())  # 0.03 m up: still floor
    assert rates(near)["phantom"] > 0.9
    assert rates(slight)["phantom"] == 0.0
    far = frame_counts(depth * 1.5, depth, K, T, None, CostmapConfig())    # the wall 1 m behind itself
    assert rates(far)["recall"] < 0.05


def test_glass_recall_counts_the_transparent_obstacle_pixels():
    depth, wall = floor_and_wall()
    glass = np.zeros((H, W), bool)
    glass[:, :40] = True
    see_through = np.where(glass & wall, np.inf, depth)  # no return where the pane is
    r = rates(frame_counts(see_through, depth, K, T, glass, CostmapConfig()))
    assert r["glass_recall"] == 0.0 and 0.4 < r["recall"] < 0.6


def test_glass_recall_by_range_puts_each_pane_pixel_in_its_band():
    glass = np.zeros((H, W), bool)
    glass[:, :40] = True
    for wall_x, band in [(0.7, "0-1m"), (1.52, "1.5-2m")]:  # pane rays: 1-1.3x wall_x
        depth, wall = floor_and_wall(wall_x)
        seen = rates(frame_counts(depth, depth, K, T, glass, CostmapConfig()))
        assert seen[f"glass_recall_{band}"] == 1.0
        assert [k for k, v in seen.items() if k.startswith("glass_recall") and v is not None] == \
            ["glass_recall", f"glass_recall_{band}"]
        missed = rates(frame_counts(np.where(glass & wall, np.inf, depth), depth, K, T, glass, CostmapConfig()))
        assert missed[f"glass_recall_{band}"] == 0.0


def make_set(root, sensor_scale: float, pose: bool = True, n: int = 2, label_scale: float | None = None):
    """Frames of floor_and_wall; label_scale: the label is the truth scaled (kept beside it)."""
    depth, _ = floor_and_wall()
    for i in range(n):
        rgb = np.random.default_rng(i).integers(0, 256, (H, W, 3), dtype=np.uint8)
        label = depth if label_scale is None else depth * label_scale
        frames.write_frame(root / f"f{i}", rgb, label, K, {"label_type": "synthetic", "world": "glass_door"},
                           sensor_depth=depth * sensor_scale, T_world_cam=T if pose else None,
                           depth_truth=None if label_scale is None else depth)
    (root / "index.txt").write_text("".join(f"f{i}\n" for i in range(n)))
    return root


@pytest.mark.parametrize("scale, phantom", [(1.0, "0.0000"), (0.7, "1.0000")])
def test_cli_scores_the_sensor(tmp_path, capsys, scale, phantom):
    data = make_set(tmp_path / "set", scale)
    out = tmp_path / "check.json"
    assert main(["nav-check", "--model", "sensor", "--data", str(data), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[2].split()[:2] == ["all", phantom]
    result = json.loads(out.read_text())
    assert result["config"]["frames"] == 2 and result["summary"]["floor_px"] > 0
    assert list(result["worlds"]) == ["glass_door"]


def test_label_is_judged_against_the_truth_beside_it(tmp_path, capsys):
    data = make_set(tmp_path / "rehab", 1.0, label_scale=0.7)
    assert main(["nav-check", "--model", "label", "--data", str(data)]) == 0
    assert capsys.readouterr().out.splitlines()[2].split()[:2] == ["all", "1.0000"]
    truth_labelled = make_set(tmp_path / "truth", 1.0)
    assert main(["nav-check", "--model", "label", "--data", str(truth_labelled)]) == 2
    assert "depth_truth.npy" in capsys.readouterr().err


def test_bad_input_names_the_problem(tmp_path, capsys):
    assert main(["nav-check", "--model", "sensor", "--data", str(tmp_path)]) == 2
    assert "no index.txt" in capsys.readouterr().err
    data = make_set(tmp_path / "no_pose", 1.0, pose=False)
    assert main(["nav-check", "--model", "sensor", "--data", str(data)]) == 2
    assert "T_world_cam" in capsys.readouterr().err
    assert main(["nav-check", "--model", "sensor", "--data", str(data), "--limit", "0"]) == 2
    assert "--limit" in capsys.readouterr().err
