"""ONNX export (torch vs onnxruntime), the torch-free runtime, and their error paths."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")
from torch import nn  # noqa: E402

from optigeo.export import ExportConfig, ExportVerificationError, export_onnx  # noqa: E402
from optigeo.geometry import depth_to_points  # noqa: E402
from optigeo.runtime import OnnxDepthModel  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class TinyConfig:
    name: str = "tiny"
    patch_size: int = 8
    output: str = "affine"


class TinyNet(nn.Module):
    """Same forward contract as optigeo.models: image -> (points B,H,W,3, mask_logits B,H,W)."""

    def __init__(self):
        super().__init__()
        torch.manual_seed(0)
        self.config = TinyConfig()
        self.net = nn.Sequential(nn.Conv2d(3, 8, 3, padding=1), nn.GELU(), nn.Conv2d(8, 4, 3, padding=1))

    def forward(self, image):
        raw = self.net(image)
        z = torch.exp(raw[:, 2:3])
        points = torch.cat([raw[:, :2] * z, z], 1).permute(0, 2, 3, 1)
        return points, raw[:, 3]


class PlaneNet(nn.Module):
    """Predicts a fixed affine point map: a known plane seen through K_net, z shifted by -t."""

    def __init__(self, h: int, w: int, K: np.ndarray, t: float):
        super().__init__()
        self.config = TinyConfig(name="plane")
        u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        depth = 2.0 / (1 - 0.2 * (u - K[0, 2]) / K[0, 0] - 0.1 * (v - K[1, 2]) / K[1, 1])
        pts = depth_to_points(depth.astype(np.float64), K)
        pts[..., 2] -= t
        self.register_buffer("pts", torch.tensor(pts, dtype=torch.float32)[None])
        self.depth = depth

    def forward(self, image):
        zero = image.mean() * 0.0
        return self.pts + zero, torch.full(image.shape[:1] + image.shape[2:], 8.0) + zero


@pytest.fixture(scope="module")
def tiny_onnx(tmp_path_factory):
    out = tmp_path_factory.mktemp("onnx") / "tiny.onnx"
    report = export_onnx(TinyNet(), out, ExportConfig(tokens=24, aspect=1.5))
    return out, report


def test_export_matches_torch_and_metadata(tiny_onnx):
    out, report = tiny_onnx
    assert report["depth_max_abs"] <= 1e-3 * report["depth_range"]
    assert (report["height"], report["width"]) == (32, 48)  # 4 x 6 patches of 8 px
    m = OnnxDepthModel(out, threads=1)
    assert (m.height, m.width, m.output_type, m.name) == (32, 48, "affine", "tiny")
    assert m.metadata["optigeo_format"] == "1"
    # an independent input, not the one the exporter verified with
    x = np.random.default_rng(9).random((1, 3, 32, 48), dtype=np.float32)
    with torch.inference_mode():
        points, logits = TinyNet()(torch.from_numpy(x))
    got = m.run(x)
    depth = points[..., 2].numpy()
    assert np.abs(got["depth"] - depth).max() <= 1e-3 * np.ptp(depth)
    np.testing.assert_allclose(got["mask"], torch.sigmoid(logits).numpy(), atol=1e-5)


def test_export_verification_fails_loudly(tmp_path):
    out = tmp_path / "strict.onnx"
    # nothing survives a float32 round trip this exactly, so verification must refuse
    with pytest.raises(ExportVerificationError, match="differs from torch"):
        export_onnx(TinyNet(), out, ExportConfig(tokens=24, aspect=1.5, rtol=1e-12))
    assert not out.exists() and not list(tmp_path.iterdir())


@pytest.mark.parametrize("given_K", [True, False])
def test_runtime_recovers_shift_and_focal(tmp_path, given_K):
    h, w = 32, 48
    K = np.array([[40.0, 0, 24.0], [0, 40.0, 16.0], [0, 0, 1]])
    net = PlaneNet(h, w, K, t=0.7)
    net.config = TinyConfig(name="plane", patch_size=8)
    export_onnx(net, tmp_path / "plane.onnx", ExportConfig(tokens=24, aspect=1.5))
    m = OnnxDepthModel(tmp_path / "plane.onnx", threads=1)
    rgb = np.zeros((h, w, 3), np.uint8)
    pred = m.infer(rgb, K if given_K else None)
    assert pred.depth.shape == (h, w) and pred.points.shape == (h, w, 3) and pred.mask.min() > 0.99
    np.testing.assert_allclose(pred.depth, net.depth, rtol=1e-4)
    np.testing.assert_allclose(pred.K, K, rtol=1e-4)
    lean = m.infer(rgb, K if given_K else None, points=False)  # what the depth sources call
    assert lean.points is None
    assert np.array_equal(lean.depth, pred.depth) and np.array_equal(lean.mask, pred.mask)


@pytest.mark.parametrize("frame", [(32, 64), (40, 48)])
def test_runtime_runs_the_centred_crop_of_the_model_aspect(tmp_path, frame):
    """A frame of another aspect is cropped, never squeezed: the model sees what training showed it."""
    h, w = 32, 48
    K = np.array([[40.0, 0, 24.0], [0, 40.0, 16.0], [0, 0, 1]])
    net = PlaneNet(h, w, K, t=0.7)
    export_onnx(net, tmp_path / "plane.onnx", ExportConfig(tokens=24, aspect=1.5))
    m = OnnxDepthModel(tmp_path / "plane.onnx", threads=1)
    H, W = frame
    y0, x0 = (H - h) // 2, (W - w) // 2
    assert m.crop_box(H, W) == (y0, x0, h, w)
    K_frame = K + np.array([[0, 0, x0], [0, 0, y0], [0, 0, 0]])
    pred = m.infer(np.zeros((H, W, 3), np.uint8), K_frame)
    inside = np.zeros((H, W), bool)
    inside[y0:y0 + h, x0:x0 + w] = True
    np.testing.assert_allclose(pred.depth[inside].reshape(h, w), net.depth, rtol=1e-4)
    assert np.all(np.isinf(pred.depth[~inside])) and np.all(pred.mask[~inside] == 0)
    assert np.all(np.isinf(pred.points[~inside]))


def test_runtime_imports_without_torch(tiny_onnx):
    out, _ = tiny_onnx
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "import numpy as np\n"
        "from optigeo.runtime import OnnxDepthModel\n"
        f"m = OnnxDepthModel({str(out)!r}, threads=1)\n"
        "p = m.infer(np.full((45, 70, 3), 128, np.uint8), np.array([[60., 0, 35], [0, 60., 22], [0, 0, 1]]))\n"
        "assert p.depth.shape == (45, 70) and p.points.shape == (45, 70, 3)\n"
        "assert sys.modules['torch'] is None\n"
        "print('ok')\n")
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"


def _graph(path: Path, in_name: str, in_shape: list, out_names: tuple[str, ...]) -> Path:
    from onnx import TensorProto, helper

    inp = helper.make_tensor_value_info(in_name, TensorProto.FLOAT, in_shape)
    outs = [helper.make_tensor_value_info(n, TensorProto.FLOAT, in_shape) for n in out_names]
    nodes = [helper.make_node("Identity", [in_name], [n]) for n in out_names]
    model = helper.make_model(helper.make_graph(nodes, "g", [inp], outs),
                              opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.save(model, path)
    return path


@pytest.mark.parametrize("in_name, in_shape, outs, expect", [
    ("pixels", [1, 3, 8, 8], ("points", "depth", "mask"), "expected one input 'image'"),
    ("image", [1, 3, "h", "w"], ("points",), "fixed H, W"),
    ("image", [1, 3, 8, 8], ("points", "depth", "mask"), "expected outputs"),
])
def test_wrong_onnx_contract(tmp_path, in_name, in_shape, outs, expect):
    path = _graph(tmp_path / "bad.onnx", in_name, in_shape, outs)
    with pytest.raises(ValueError, match=expect) as info:
        OnnxDepthModel(path)
    assert str(path) in str(info.value) and "got" in str(info.value)


def test_runtime_missing_and_garbage_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.onnx"):
        OnnxDepthModel(tmp_path / "nope.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="junk.onnx"):
        OnnxDepthModel(tmp_path / "junk.onnx")


def test_export_cli_checkpoint_and_wrong_architecture(tmp_path, capsys):
    from experiments.cli import main
    from optigeo import checkpoint
    from optigeo.models import build_model

    ckpt = checkpoint.save(tmp_path / "ti8.pt", build_model("optigeo-ti8"))
    out = tmp_path / "ti8.onnx"
    assert main(["export", str(ckpt), "--out", str(out), "--tokens", "24", "--aspect", "1.5"]) == 0
    assert OnnxDepthModel(out).name == "optigeo-ti8"
    code = main(["export", str(ckpt), "--out", str(tmp_path / "x.onnx"), "--expect", "optigeo-s"])
    err = capsys.readouterr().err
    assert code == 2 and "ti8.pt" in err and "optigeo-s" in err
