"""Label rehabilitation: a leaking sensor label is replaced densely by a teacher aligned to
it, written as a new dataset (input untouched, resumable, failures listed) and scored
against the clean truth. Teachers are real model files the product loads: an exported
ONNX "oracle" whose depth is the scene's true depth under an unknown affine map, and a
tiny torch checkpoint."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from experiments.cli import main
from optigeo.frames import read_frame, read_index, write_frame
from optigeo.rehab import rehabilitate

torch = pytest.importorskip("torch", reason="exporting the test teachers needs torch")
torch.set_num_threads(1)

H, W = 48, 64
K = np.array([[50.0, 0, W / 2], [0, 50.0, H / 2], [0, 0, 1]])
A, B = 0.4, -0.2  # the oracle's depth is (true - B) / A


def _scene(seed: int = 0):
    """True depth: a tilted wall with a nearer glass pane; the sensor sees through the pane."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:H, 0:W]
    wall = 2.5 + 0.03 * u + 0.01 * v
    pane = (u > 24) & (u < 41) & (v > 14) & (v < 27)  # 6 % of the image
    true = np.where(pane, 1.5, wall).astype(np.float32)
    sensor = true + rng.normal(0, 0.005, true.shape).astype(np.float32)
    sensor[pane] = wall[pane] + 0.3  # background leakage through the glass
    sensor[:2] = 0.0                 # no return
    return true, sensor.astype(np.float32), pane


def test_rehabilitate_recovers_true_depth_under_leak():
    true, sensor, pane = _scene()
    res = rehabilitate((true - B) / A, sensor, tau=0.1)
    assert abs(res.fit.a - A) < 0.01 and abs(res.fit.b - B) < 0.02
    np.testing.assert_allclose(res.depth[pane], true[pane], atol=0.02)
    np.testing.assert_allclose(res.depth, true, atol=0.03)
    # the sensor itself is off by > 1 m there, and an untrimmed fit is biased
    assert np.abs(sensor[pane] - true[pane]).min() > 1.0
    plain = rehabilitate((true - B) / A, sensor, tau=0.0)
    assert np.abs(plain.depth[pane] - true[pane]).mean() > 5 * np.abs(res.depth[pane] - true[pane]).mean()
    assert 0.89 <= res.fit.kept_fraction <= 0.91 and res.fit.n_valid == (sensor > 0).sum()


def test_rehabilitate_marks_no_surface_and_rejects_bad_input():
    true, sensor, _ = _scene()
    rel = ((true - B) / A).copy()
    rel[-3:] = np.inf
    res = rehabilitate(rel, sensor)
    assert np.isposinf(res.depth[-3:]).all() and np.isfinite(res.depth[:-3]).all()
    with pytest.raises(ValueError, match="shape"):
        rehabilitate(rel[:10], sensor)
    with pytest.raises(ValueError, match="tau"):
        rehabilitate(rel, sensor, tau=1.0)
    with pytest.raises(ValueError, match="valid"):
        rehabilitate(rel, np.zeros_like(sensor))


class _Cfg:
    name, patch_size, output = "oracle", 8, "affine"


class OracleNet(torch.nn.Module):
    """A fixed point map: the scene's true depth under the affine map (A, B), seen through K."""

    def __init__(self):
        super().__init__()
        from optigeo.geometry import depth_to_points

        self.config = _Cfg()
        true, _, _ = _scene()
        rel = ((true - B) / A).astype(np.float64)
        self.register_buffer("pts", torch.tensor(depth_to_points(rel, K), dtype=torch.float32)[None])

    def forward(self, image):
        zero = image.mean() * 0.0
        return self.pts + zero, torch.full((1, H, W), 9.0) + zero


@pytest.fixture(scope="module")
def oracle(tmp_path_factory) -> Path:
    from optigeo.export import ExportConfig, export_onnx

    path = tmp_path_factory.mktemp("teacher") / "oracle.onnx"
    report = export_onnx(OracleNet(), path, ExportConfig(tokens=48, aspect=W / H))
    assert (report["height"], report["width"]) == (H, W)
    return path


def _dataset(root: Path, n: int = 3, empty: tuple[int, ...] = ()) -> Path:
    """n sensor-labelled frames (depth.npy = sensor, depth_truth.npy = truth) and one synthetic frame."""
    names = []
    for i in range(n):
        true, sensor, pane = _scene(i)
        if i in empty:
            sensor[:] = 0.0  # the sensor saw nothing: no fit possible
        rgb = np.full((H, W, 3), 120, np.uint8)
        rgb[pane] = 200
        write_frame(root / "frames" / f"f{i}", rgb, sensor, K, {"label_type": "sensor", "seed": i},
                    sensor_depth=sensor, masks={"transparent": pane}, depth_truth=true)
        names.append(f"frames/f{i}")
    true, _, _ = _scene()
    write_frame(root / "frames" / "synth", np.full((H, W, 3), 90, np.uint8), true, K, {"label_type": "synthetic"})
    (root / "index.txt").write_text("\n".join(names + ["frames/synth"]) + "\n")
    return root


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _rehab(teacher: Path, data: Path, out: Path, *extra: str) -> int:
    return main(["rehab", "--teacher", str(teacher), "--data", str(data), "--out", str(out), "--threads", "1", *extra])


def test_new_dataset_dense_label_and_quality(oracle, tmp_path, capsys):
    data = _dataset(tmp_path / "in")
    before = _files(data)
    assert _rehab(oracle, data, tmp_path / "out") == 0
    printed = capsys.readouterr().out
    assert _files(data) == before  # the input is only read
    out = tmp_path / "out"
    assert [p.relative_to(out).as_posix() for p in read_index(out)] == ["frames/f0", "frames/f1", "frames/f2",
                                                                        "frames/synth"]
    for i in range(3):
        true, sensor, pane = _scene(i)
        rec = read_frame(out / "frames" / f"f{i}")
        assert rec.meta["label_type"] == "rehabilitated" and rec.meta["label_type_original"] == "sensor"
        assert rec.meta["rehab"]["tau"] == 0.1 and "oracle" in rec.meta["rehab"]["teacher"]
        # dense: every pixel, the leaking pane and the no-return rows included, is the truth
        np.testing.assert_allclose(rec.depth, true, atol=0.02)
        np.testing.assert_array_equal(rec.sensor_depth, sensor)
        np.testing.assert_array_equal(rec.depth_truth, true)
    assert _files(out / "frames" / "synth") == _files(data / "frames" / "synth")  # copied as it was
    q = json.loads((out / "label_quality.json").read_text())["quality"]
    assert q["frames"] == 3
    assert q["sensor"]["transparent"]["abs_rel"] > 0.5 and q["sensor"]["transparent"]["delta_1.05"] == 0.0
    assert q["rehabilitated"]["transparent"]["abs_rel"] < 0.01
    assert q["rehabilitated"]["transparent"]["delta_1.05"] == 1.0
    assert q["rehabilitated"]["opaque"]["coverage"] == 1.0 > q["sensor"]["opaque"]["coverage"]
    info = json.loads((out / "dataset.json").read_text())
    assert info["counts"] == {"rehabilitated": 3, "copied": 1, "failed": 0}
    assert "rehabilitated transparent" in printed and "3 rehabilitated" in printed


def test_failed_fit_left_out_and_listed(oracle, tmp_path):
    data = _dataset(tmp_path / "in", empty=(1,))
    assert _rehab(oracle, data, tmp_path / "out") == 0
    out = tmp_path / "out"
    assert "frames/f1" not in [p.relative_to(out).as_posix() for p in read_index(out)]
    assert not (out / "frames" / "f1").exists()  # never written with its old label
    info = json.loads((out / "dataset.json").read_text())
    assert info["counts"]["failed"] == 1 and info["failed"][0]["frame"] == "frames/f1"
    assert "sensor return" in info["failed"][0]["reason"]


def test_rerun_resumes_identically_and_refuses_another_tau(oracle, tmp_path, capsys):
    data = _dataset(tmp_path / "in")
    assert _rehab(oracle, data, tmp_path / "full") == 0
    out = tmp_path / "part"
    assert _rehab(oracle, data, out) == 0
    # a killed run: a frame missing, its temporary left, root files half-written
    shutil.rmtree(out / "frames" / "f1")
    (out / "frames" / ".f1.tmp-k1ll3d").mkdir()
    (out / ".dataset.json.x9.tmp").write_bytes(b"{")
    (out / "dataset.json").unlink()
    assert _rehab(oracle, data, out) == 0
    assert _files(out) == _files(tmp_path / "full")
    before = _files(out)
    capsys.readouterr()
    assert _rehab(oracle, data, out, "--tau", "0.2") == 2
    assert "another source, teacher or tau" in capsys.readouterr().err
    assert _files(out) == before


def test_every_frame_validated_before_anything_is_written(oracle, tmp_path, capsys):
    data = _dataset(tmp_path / "in")
    (data / "frames" / "f2" / "depth.npy").write_bytes(b"not an array")
    assert _rehab(oracle, data, tmp_path / "new" / "out") == 2
    err = capsys.readouterr().err.strip()
    assert "f2" in err and "depth.npy" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("extra,match", [(["--tau", "1.0"], "tau"), (["--threads", "0"], "threads"),
                                         (["--tokens", "5"], "tokens")])
def test_bad_arguments_create_nothing(oracle, tmp_path, capsys, extra, match):
    data = _dataset(tmp_path / "in", n=1)
    assert _rehab(oracle, data, tmp_path / "new" / "out", *extra) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "new").exists()


def test_refuses_missing_teacher_and_out_inside_input(oracle, tmp_path, capsys):
    data = _dataset(tmp_path / "in", n=1)
    before = _files(data)
    assert _rehab(tmp_path / "missing.pt", data, tmp_path / "out") == 2
    assert _rehab(oracle, data, data / "rehab") == 2
    assert "overlap" in capsys.readouterr().err
    assert _files(data) == before and not (tmp_path / "out").exists()


def test_inverted_teacher_fails_the_fit(tmp_path):
    """An (untrained) teacher whose depth falls where the sensor's rises gives a < 0: failed."""
    from optigeo.checkpoint import save
    from optigeo.models import build_model

    torch.manual_seed(0)
    ckpt = save(tmp_path / "teacher.pt", build_model("optigeo-ti8", dim_proj=32, head_widths=(16, 16, 16)))
    assert _rehab(ckpt, _dataset(tmp_path / "in", n=1), tmp_path / "out") == 0
    info = json.loads((tmp_path / "out" / "dataset.json").read_text())
    assert info["counts"]["failed"] == 1 and "not positive" in info["failed"][0]["reason"]


def test_torch_checkpoint_teacher(tmp_path):
    from optigeo.checkpoint import load_model, save
    from optigeo.models import build_model
    from optigeo.rehab import ModelTeacher

    torch.manual_seed(1)  # an untrained teacher whose depth happens to follow the sensor's (a > 0)
    ckpt = save(tmp_path / "teacher.pt", build_model("optigeo-ti8", dim_proj=32, head_widths=(16, 16, 16)))
    data = _dataset(tmp_path / "in", n=2)
    assert _rehab(ckpt, data, tmp_path / "out") == 0
    assert json.loads((tmp_path / "out" / "dataset.json").read_text())["counts"]["rehabilitated"] == 2
    rec = read_frame(tmp_path / "out" / "frames" / "f1")
    assert rec.meta["label_type"] == "rehabilitated" and "ti8" in rec.meta["rehab"]["teacher"]
    teacher_depth = ModelTeacher(load_model(ckpt))(rec.rgb)
    expected = rehabilitate(teacher_depth, rec.sensor_depth, 0.1).depth
    np.testing.assert_allclose(rec.depth, np.nan_to_num(expected, nan=0.0, posinf=np.inf), rtol=1e-5)
