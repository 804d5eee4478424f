"""An exported ONNX back into a trainable model (optigeo.onnx_import) and fine-tuning it."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from optigeo.export import ExportConfig, compare_with_torch, export_onnx, fp16_weights  # noqa: E402
from optigeo.models import build_model  # noqa: E402
from optigeo.onnx_import import import_onnx  # noqa: E402
from optigeo.train import TrainConfig, train  # noqa: E402
from tests.test_train import make_planes_dataset  # noqa: E402


def _trained_like(name: str, seed: int, **overrides):
    """A model whose BatchNorm statistics and affine are far from the identity, as after training."""
    torch.manual_seed(seed)
    model = build_model(name, **overrides).eval()
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
                c = m.num_features
                m.running_mean.copy_(torch.randn(c, generator=gen) * 0.5)
                m.running_var.copy_(torch.rand(c, generator=gen) + 0.5)
                m.weight.copy_(torch.rand(c, generator=gen) + 0.5)
                m.bias.copy_(torch.randn(c, generator=gen) * 0.2)
    return model


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    model = _trained_like("optigeo-m3", 7, output="metric")
    path = tmp_path_factory.mktemp("onnx") / "m3.onnx"
    export_onnx(model, path, ExportConfig(tokens=16, aspect=1.767))
    return model, path


def test_import_reproduces_the_exported_file(exported):
    """The export folded every BatchNorm away; the imported model still gives the file's
    outputs (and the original model's) on an input the import never checked."""
    original, path = exported
    imported = import_onnx(path, "optigeo-m3")
    image = np.random.default_rng(11).random((1, 3, 96, 160), dtype=np.float32)
    report = compare_with_torch(imported, path, image)
    assert report["depth_max_abs"] <= 1e-4 * report["depth_range"] and report["mask_max_abs"] <= 1e-5
    with torch.inference_mode():
        a, b = original(torch.from_numpy(image)), imported(torch.from_numpy(image))
    assert float((a[0] - b[0]).abs().max()) <= 1e-4 * float(a[0].abs().max())  # folding moves the last digits
    norms = [m for m in imported.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    assert len(norms) > 30 and all(float(m.running_mean.abs().max()) == 0.0 for m in norms)


def test_import_fp16_weights(exported, tmp_path):
    """fp16 storage (weights behind Casts, as `export --weights fp16` writes them) reads back."""
    import onnx

    proto = onnx.load(str(exported[1]))
    fp16_weights(proto)
    path = tmp_path / "half.onnx"
    onnx.save(proto, str(path))
    imported = import_onnx(path, "optigeo-m3")
    report = compare_with_torch(imported, path, np.random.default_rng(2).random((1, 3, 96, 160), dtype=np.float32))
    assert report["depth_max_abs"] <= 1e-3 * report["depth_range"]  # exp of a random head: wide range


def test_bad_files_are_refused(exported, tmp_path, ramp_onnx):
    _, path = exported
    with pytest.raises(FileNotFoundError, match="nope.onnx"):
        import_onnx(tmp_path / "nope.onnx", "optigeo-m3")
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a protobuf at all")
    with pytest.raises(ValueError, match="junk.onnx"):
        import_onnx(junk, "optigeo-m3")
    with pytest.raises(ValueError, match="holds model 'optigeo-m3', not 'optigeo-r18'"):
        import_onnx(path, "optigeo-r18")
    with pytest.raises(ValueError, match="output 'metric'"):
        import_onnx(path, "optigeo-m3", {"output": "affine"})
    with pytest.raises(ValueError, match="do not reproduce|no tensor|values"):
        import_onnx(path, "optigeo-m3", {"dim_proj": 64})  # another head than the file's
    with pytest.raises(ValueError, match="holds model"):
        import_onnx(ramp_onnx(tmp_path / "ramp.onnx", "metric"), "optigeo-m3")  # an optigeo export of another network


def test_fine_tune_from_onnx_keeps_the_frozen_statistics(exported, tmp_path):
    """An ONNX init needs freeze_norm; with it, a step learns while every BatchNorm keeps the
    identity statistics the import gave it, and the same config gives the same weights."""
    _, path = exported
    data = make_planes_dataset(tmp_path / "planes", n=4, h=96, w=160)
    base = dict(model="optigeo-m3", model_overrides={"output": "metric"}, data=[str(data)], steps=2,
                batch_size=2, lr_encoder=1e-3, lr_head=1e-3, amp="none", ckpt_every=1000, progress=False,
                seed=1, threads=1, init=str(path))
    with pytest.raises(ValueError, match="freeze_norm"):
        TrainConfig.from_dict({**base, "out": str(tmp_path / "x")})
    runs = [train(TrainConfig.from_dict({**base, "out": str(tmp_path / f"r{i}"), "freeze_norm": True}))
            for i in range(2)]
    a, b = (torch.load(r.out / "last.pt", weights_only=True)["model"] for r in runs)
    start = import_onnx(path, "optigeo-m3").state_dict()
    stats = [k for k in a if k.endswith("running_mean")]
    assert stats and all(float(a[k].abs().max()) == 0.0 for k in stats)
    assert all(torch.equal(a[k], b[k]) for k in a)
    moved = [k for k in a if k.endswith("weight") and not torch.equal(a[k], start[k])]
    assert len(moved) > 50
