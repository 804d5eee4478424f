"""Models: parameter counts (meta device), shapes, positivity, token control, checkpoints."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from optigeo import checkpoint  # noqa: E402
from optigeo.augment import size_for_tokens  # noqa: E402
from optigeo.models import MODEL_CONFIGS, build_model, count_parameters  # noqa: E402

CPU_MODELS = ["optigeo-r18", "optigeo-r34", "optigeo-ti8"]
SMALL = dict(dim_proj=32, head_widths=(16, 16, 16))  # a narrow head keeps these tests fast


def _meta_count(name: str) -> dict[str, int]:
    with torch.device("meta"):
        return count_parameters(build_model(name))


@pytest.mark.parametrize("name,paper,tol", [("optigeo-s", 30.1e6, 0.03), ("optigeo-l", 314e6, 0.05)])
def test_paper_parameter_counts(name, paper, tol):
    n = _meta_count(name)
    assert abs(n["total"] - paper) <= tol * paper, n


def test_hplus_encoder_matches_timm_and_head_is_shared_design():
    n = _meta_count("optigeo-hplus")
    assert abs(n["encoder"] - 840.5e6) < 0.1e6
    s, l = _meta_count("optigeo-s"), _meta_count("optigeo-l")
    # same head; only the 1x1 input projections grow with the encoder width
    assert 0 < l["head"] - s["head"] == 4 * (1024 - 384) * 512
    print(f"optigeo-hplus total {n['total'] / 1e6:.1f}M (paper teacher ~940M)")


def test_unknown_model_lists_valid_names():
    with pytest.raises(ValueError, match="optigeo-s"):
        build_model("optigeo-xl")
    with pytest.raises(ValueError, match="head_widths"):
        build_model("optigeo-r18", head_widths=())
    with pytest.raises(ValueError, match="output"):
        build_model("optigeo-r18", output="disparity")


@pytest.mark.parametrize("name", CPU_MODELS)
def test_forward_shapes_and_positive_depth(name):
    torch.manual_seed(0)
    model = build_model(name).eval()
    p = model.config.patch_size
    x = torch.rand(2, 3, 2 * 32, 3 * 32)
    assert x.shape[2] % p == 0
    with torch.no_grad():
        points, logits = model(x)
    assert points.shape == (2, 64, 96, 3) and logits.shape == (2, 64, 96)
    assert points.dtype == torch.float32 and bool((points[..., 2] > 0).all())
    assert dataclasses.asdict(model.config)["name"] == name
    json.dumps(dataclasses.asdict(model.config))  # serialisable


def test_metric_output_and_bf16_autocast():
    model = build_model("optigeo-ti8", output="metric").eval()
    x = torch.rand(1, 3, 32, 48)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        points, logits = model(x)
    assert points.dtype == torch.float32 and torch.isfinite(points).all()


def test_infer_returns_input_resolution():
    model = build_model("optigeo-r18").eval()
    rgb = np.random.default_rng(0).integers(0, 255, (50, 70, 3), dtype=np.uint8)
    out = model.infer(rgb, num_tokens=12)
    assert out["points"].shape == (50, 70, 3) and out["mask"].dtype == bool
    np.testing.assert_array_equal(out["depth"], out["points"][..., 2])


@pytest.mark.parametrize("tokens,aspect,patch", [(1000, 4 / 3, 16), (3600, 16 / 9, 16), (1000, 1.0, 14), (50, 0.5, 8)])
def test_size_for_tokens(tokens, aspect, patch):
    h, w = size_for_tokens(tokens, aspect, patch)
    assert h % patch == 0 and w % patch == 0
    assert abs(h * w / patch**2 - tokens) / tokens < 0.06
    assert abs(w / h - aspect) / aspect < 0.1
    with pytest.raises(ValueError):
        size_for_tokens(0, 1.0)


def test_onnx_export_matches_torch(tmp_path):
    ort = pytest.importorskip("onnxruntime")
    model = build_model("optigeo-ti8", **SMALL).eval()
    x = torch.rand(1, 3, 32, 48)
    path = tmp_path / "m.onnx"
    torch.onnx.export(model, (x,), str(path), opset_version=17, dynamo=False,
                      input_names=["image"], output_names=["points", "mask_logits"])
    points, logits = ort.InferenceSession(str(path)).run(None, {"image": x.numpy()})
    with torch.no_grad():
        tp, tl = model(x)
    np.testing.assert_allclose(points, tp.numpy(), atol=1e-4, rtol=1e-4)
    np.testing.assert_allclose(logits, tl.numpy(), atol=1e-4, rtol=1e-4)


def test_checkpoint_round_trip_and_mismatch(tmp_path):
    torch.manual_seed(1)
    model = build_model("optigeo-ti8", **SMALL)
    opt = torch.optim.AdamW(model.parameters())
    path = checkpoint.save(tmp_path / "a.pt", model, opt, step=7, extra={"note": "x"})
    assert not list(tmp_path.glob(".*tmp"))  # no temp file left behind
    loaded = checkpoint.load_model(path, expect="optigeo-ti8")
    x = torch.rand(1, 3, 32, 32)
    with torch.no_grad():
        assert torch.equal(loaded(x)[0], model.eval()(x)[0])
    assert checkpoint.load(path)["step"] == 7
    with pytest.raises(ValueError, match=r"a\.pt.*'optigeo-ti8'.*'optigeo-r18'"):
        checkpoint.load_model(path, expect="optigeo-r18")
    with pytest.raises(ValueError, match="differs"):
        checkpoint.load_into(path, build_model("optigeo-ti8", dim_proj=16, head_widths=(16, 16, 16)))
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="junk.pt"):
        checkpoint.load_model(tmp_path / "junk.pt")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match="foreign.pt.*format"):
        checkpoint.load_model(tmp_path / "foreign.pt")
    with pytest.raises(FileNotFoundError):
        checkpoint.load_model(tmp_path / "missing.pt")


def test_encoder_weights_from_local_file(tmp_path):
    src = build_model("optigeo-ti8", **SMALL)
    torch.save(src.encoder.state_dict(), tmp_path / "enc.pth")
    dst = build_model("optigeo-ti8", weights=str(tmp_path / "enc.pth"), **SMALL)
    for (k, a), b in zip(src.encoder.state_dict().items(), dst.encoder.state_dict().values()):
        assert torch.equal(a, b), k
    torch.save({"foo": torch.zeros(1)}, tmp_path / "bad.pth")
    with pytest.raises(ValueError, match="missing"):
        build_model("optigeo-ti8", weights=str(tmp_path / "bad.pth"), **SMALL)


def test_all_presets_build_on_meta():
    for name in MODEL_CONFIGS:
        assert _meta_count(name)["total"] > 1e6
