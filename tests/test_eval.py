"""`optigeo eval`: sensor baseline on real ClearGrasp frames, ONNX/.pt models, bad input."""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from experiments.cli import main
from optigeo import frames
from optigeo.geometry import depth_to_points

CLEARGRASP = Path(__file__).resolve().parents[1] / "data" / "cleargrasp-real-d435"  # shipped in the repo
H, W = 64, 96
K = np.array([[80.0, 0, 48.0], [0, 80.0, 32.0], [0, 0, 1]])


def plane(h=H, w=W):
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    return (1.5 / (1 - 0.25 * (u - K[0, 2]) / K[0, 0] + 0.15 * (v - K[1, 2]) / K[1, 1])).astype(np.float32)


def make_frames(root: Path, n: int = 2) -> Path:
    trans = np.zeros((H, W), bool)
    trans[20:40, 30:60] = True
    for i in range(n):
        rgb = np.random.default_rng(i).integers(0, 256, (H, W, 3), dtype=np.uint8)
        frames.write_frame(root / f"f{i}", rgb, plane(), K, {"label_type": "synthetic"},
                           sensor_depth=np.where(trans, 0.0, plane()), masks={"transparent": trans})
    (root / "index.txt").write_text("".join(f"f{i}\n" for i in range(n)))
    return root


def run_eval(capsys, *args) -> tuple[int, str, str]:
    code = main(["eval", *map(str, args)])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_sensor_baseline_on_cleargrasp(tmp_path, capsys):
    js = tmp_path / "res.json"
    code, out, _ = run_eval(capsys, "--model", "sensor", "--data", CLEARGRASP, "--json", js)
    assert code == 0
    assert "AbsRel" in out and "transparent" in out and "opaque" in out and "[cleargrasp]" in out
    res = json.loads(js.read_text())
    s = res["summary"]
    assert res["config"]["align"] == "none" and s["transparent"]["frames"] == 4
    # dataset README: no return on 45/22/75/58% of the transparent pixels
    assert s["transparent"]["coverage"] == pytest.approx(1 - np.mean([0.454, 0.223, 0.746, 0.576]), abs=0.005)
    # ... and opaque returns have AbsRel 0.24-0.43%; transparent returns are far worse
    assert 0.002 < s["opaque"]["abs_rel"] < 0.0045
    assert s["transparent"]["abs_rel"] > 5 * s["opaque"]["abs_rel"]
    # the smoothed real ground truth has no depth step > 5% between neighbours: BF1 undefined
    assert "boundary_f1" not in s["all"]


@dataclass(frozen=True)
class Cfg:
    name: str = "plane"
    patch_size: int = 8
    output: str = "affine"


def test_onnx_model_perfect_plane(tmp_path, capsys):
    torch = pytest.importorskip("torch")
    from optigeo.export import ExportConfig, export_onnx

    class PlaneNet(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.config = Cfg()
            pts = depth_to_points(plane().astype(np.float64), K)
            pts[..., 2] += 0.4  # an affine (z-shifted) prediction
            self.register_buffer("pts", torch.tensor(pts, dtype=torch.float32)[None])

        def forward(self, image):
            return self.pts + image.mean() * 0, torch.full((1, H, W), 9.0) + image.mean() * 0

    onnx_path = tmp_path / "plane.onnx"
    export_onnx(PlaneNet(), onnx_path, ExportConfig(tokens=96, aspect=1.5))
    data = make_frames(tmp_path / "ds")
    js = tmp_path / "r.json"
    code, out, _ = run_eval(capsys, "--model", onnx_path, "--data", data, "--json", js, "--regions", "all,transparent")
    assert code == 0, out
    s = json.loads(js.read_text())["summary"]
    assert set(s) == {"all", "transparent"}
    assert s["all"]["abs_rel"] < 1e-4 and s["all"]["delta_1.05"] == 1.0 and s["all"]["coverage"] == 1.0
    # the sensor baseline of the same frames: blind on the transparent patch
    code, out, err = run_eval(capsys, "--model", "sensor", "--data", data, "--json", js)
    assert code == 2 and "--force" in err  # the earlier result is not overwritten unasked
    code, out, _ = run_eval(capsys, "--model", "sensor", "--data", data, "--json", js, "--force")
    s = json.loads(js.read_text())["summary"]
    assert code == 0 and s["transparent"]["coverage"] == 0.0 and s["opaque"]["abs_rel"] < 1e-6


def test_checkpoint_model_runs(tmp_path, capsys):
    pytest.importorskip("torch")
    from optigeo import checkpoint
    from optigeo.models import build_model

    ckpt = checkpoint.save(tmp_path / "m.pt", build_model("optigeo-ti8"))
    code, out, err = run_eval(capsys, "--model", ckpt, "--data", make_frames(tmp_path / "ds", 1), "--tokens", "96")
    assert code == 0, err
    assert "AbsRel" in out and "(affine)" in out


def test_bad_inputs_exit_2(tmp_path, capsys):
    ds = tmp_path / "cg"
    ds.mkdir()
    for f in CLEARGRASP.glob("000000080-*"):
        shutil.copy(f, ds)
    shutil.copy(CLEARGRASP / "camera_intrinsics.yaml", ds)
    (ds / "000000080-mask.png").unlink()
    code, _, err = run_eval(capsys, "--model", "sensor", "--data", ds)
    assert code == 2 and "000000080-mask.png" in err and "missing" in err
    (ds / "camera_intrinsics.yaml").write_text("fx: nan\nfy: 921\ncx: 642\ncy: 359\n")
    code, _, err = run_eval(capsys, "--model", "sensor", "--data", ds)
    assert code == 2 and "camera_intrinsics.yaml" in err and "intrinsics" in err
    code, _, err = run_eval(capsys, "--model", "model.txt", "--data", make_frames(tmp_path / "f", 1))
    assert code == 2 and "model.txt" in err
    code, _, err = run_eval(capsys, "--model", "sensor", "--data", tmp_path / "nowhere")
    assert code == 2 and "nowhere" in err


def test_nan_intrinsics_frames_exit_2(tmp_path, capsys):
    data = make_frames(tmp_path / "ds", 1)
    meta = json.loads((data / "f0" / "meta.json").read_text())
    meta["K"][1][1] = float("nan")
    (data / "f0" / "meta.json").write_text(json.dumps(meta))
    code, _, err = run_eval(capsys, "--model", "sensor", "--data", data)
    assert code == 2 and "f0/meta.json" in err and "non-finite" in err


@pytest.mark.parametrize("holes, expect_perfect", [(False, True), (True, False)])
def test_boundary_f1_reported_when_gt_has_edges(tmp_path, capsys, holes, expect_perfect):
    depth = plane()
    depth[20:40, 30:60] = 0.8  # a box in front of the plane: a real depth step
    box = np.zeros((H, W), bool)
    box[18:42, 28:62] = True
    sensor = np.where(box, 0.0, depth) if holes else depth
    frames.write_frame(tmp_path / "ds" / "f0", np.zeros((H, W, 3), np.uint8), depth, K, {},
                       sensor_depth=sensor.astype(np.float32), masks={"transparent": box})
    (tmp_path / "ds" / "index.txt").write_text("f0\n")
    js = tmp_path / "r.json"
    assert run_eval(capsys, "--model", "sensor", "--data", tmp_path / "ds", "--json", js)[0] == 0
    bf1 = json.loads(js.read_text())["summary"]["all"]["boundary_f1"]
    assert (bf1 == pytest.approx(1.0)) if expect_perfect else (bf1 < 0.5)
