"""Label rehabilitation: a leaking sensor region is recovered from an injected teacher."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from optigeo.frames import read_frame, write_frame
from optigeo.rehab import ModelTeacher, rehab_dataset, rehabilitate

H, W = 48, 64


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


class AffineTeacher:
    """Teacher with known relative depth: true depth under an unknown affine map."""

    def __init__(self, true: np.ndarray, a: float = 0.4, b: float = -0.2) -> None:
        self.rel = ((true - b) / a).astype(np.float32)  # a * rel + b = true

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        return self.rel


def test_rehabilitate_recovers_true_depth_under_leak():
    true, sensor, pane = _scene()
    res = rehabilitate(AffineTeacher(true)(None), sensor, tau=0.1)
    assert abs(res.fit.a - 0.4) < 0.01 and abs(res.fit.b + 0.2) < 0.02
    np.testing.assert_allclose(res.depth[pane], true[pane], atol=0.02)
    np.testing.assert_allclose(res.depth, true, atol=0.03)
    # the sensor itself is off by > 1.5 m there, and an untrimmed fit is biased
    assert np.abs(sensor[pane] - true[pane]).min() > 1.0
    plain = rehabilitate(AffineTeacher(true)(None), sensor, tau=0.0)
    assert np.abs(plain.depth[pane] - true[pane]).mean() > 5 * np.abs(res.depth[pane] - true[pane]).mean()
    assert 0.89 <= res.fit.kept_fraction <= 0.91 and res.fit.n_valid == (sensor > 0).sum()


def test_rehabilitate_marks_no_surface_and_rejects_bad_input():
    true, sensor, _ = _scene()
    rel = AffineTeacher(true)(None).copy()
    rel[-3:] = np.inf
    res = rehabilitate(rel, sensor)
    assert np.isposinf(res.depth[-3:]).all() and np.isfinite(res.depth[:-3]).all()
    with pytest.raises(ValueError, match="shape"):
        rehabilitate(rel[:10], sensor)
    with pytest.raises(ValueError, match="tau"):
        rehabilitate(rel, sensor, tau=1.0)
    with pytest.raises(ValueError, match="valid"):
        rehabilitate(rel, np.zeros_like(sensor))


def _dataset(root: Path, n: int = 3) -> Path:
    names = []
    for i in range(n):
        true, sensor, pane = _scene(i)
        rgb = np.full((H, W, 3), 120, np.uint8)
        rgb[pane] = 200
        K = np.array([[50.0, 0, W / 2], [0, 50.0, H / 2], [0, 0, 1]])
        write_frame(root / f"f{i}", rgb, sensor, K, {"label_type": "sensor", "seed": i}, sensor_depth=sensor)
        names.append(f"f{i}")
    write_frame(root / "synth", rgb, true, K, {"label_type": "synthetic"})  # no sensor: untouched
    (root / "index.txt").write_text("\n".join(names + ["synth"]) + "\n")
    return root


def test_rehab_dataset_rewrites_keeps_originals_and_resumes(tmp_path):
    root = _dataset(tmp_path / "ds")
    true0, sensor0, pane0 = _scene(0)
    teacher = AffineTeacher(true0)
    s = rehab_dataset(root, teacher, tau=0.1)
    assert (s.rehabilitated, s.no_sensor, s.failed) == (3, 1, 0)
    rec = read_frame(root / "f0")
    assert rec.meta["label_type"] == "rehabilitated" and rec.meta["label_type_original"] == "sensor"
    np.testing.assert_allclose(rec.depth[pane0], true0[pane0], atol=0.02)
    np.testing.assert_array_equal(np.load(root / "f0" / "depth_original.npy"), sensor0)
    assert set(rec.meta["rehab"]) >= {"a", "b", "kept_fraction", "residual_quantile", "n_valid"}
    assert read_frame(root / "synth").meta["label_type"] == "synthetic"
    lines = (root / "rehab_stats.jsonl").read_text().splitlines()
    assert len(lines) == 3 and json.loads(lines[0])["frame"] == "f0"
    again = rehab_dataset(root, teacher, tau=0.1)  # resumable: nothing redone
    assert (again.rehabilitated, again.already_done) == (0, 3)
    np.testing.assert_array_equal(np.load(root / "f0" / "depth_original.npy"), sensor0)


def test_interrupted_frame_keeps_original(tmp_path):
    """A crash after depth.npy was replaced but before meta.json: rerun must not lose the original."""
    root = _dataset(tmp_path / "ds", n=1)
    true0, sensor0, _ = _scene(0)
    np.save(root / "f0" / "depth_original.npy", sensor0)
    np.save(root / "f0" / "depth.npy", np.full_like(sensor0, 9.0))  # half-done state
    rehab_dataset(root, AffineTeacher(true0))
    np.testing.assert_array_equal(np.load(root / "f0" / "depth_original.npy"), sensor0)


def test_end_to_end_with_real_tiny_checkpoint(tmp_path):
    torch = pytest.importorskip("torch")
    from experiments.cli import main
    from optigeo.checkpoint import save
    from optigeo.models import build_model

    torch.manual_seed(0)
    ckpt = save(tmp_path / "teacher.pt", build_model("optigeo-ti8", dim_proj=32, head_widths=(16, 16, 16)))
    root = _dataset(tmp_path / "ds", n=2)
    assert main(["rehab", "--teacher", str(ckpt), "--data", str(root), "--tau", "0.1"]) == 0
    rec = read_frame(root / "f1")
    assert rec.meta["label_type"] == "rehabilitated" and "ti8" in rec.meta["rehab"]["teacher"]
    teacher_depth = ModelTeacher(build_model_from(ckpt))(rec.rgb)
    expected = rehabilitate(teacher_depth, rec.sensor_depth, 0.1).depth
    np.testing.assert_allclose(rec.depth, expected, rtol=1e-5, equal_nan=True)
    assert main(["rehab", "--teacher", str(tmp_path / "missing.pt"), "--data", str(root)]) == 2


def build_model_from(path):
    from optigeo.checkpoint import load_model
    return load_model(path)
