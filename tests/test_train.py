"""Training loop: config validation, overfitting a few frames, exact resume, seeding."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from optigeo.frames import write_frame  # noqa: E402
from optigeo.train import TrainConfig, native_cpu_bf16, train  # noqa: E402


def make_planes_dataset(root, n: int = 8, seed: int = 0, h: int = 64, w: int = 96):
    """n analytic frames: a tilted textured wall with a nearer box face, rendered in numpy.

    The RGB carries the geometry (world-anchored checker texture, darker box,
    shading by depth), so a network can overfit the depth from the image.
    """
    rng = np.random.default_rng(seed)
    K = np.array([[0.8 * w, 0, w / 2], [0, 0.8 * w, h / 2], [0, 0, 1]])
    v, u = np.mgrid[0:h, 0:w] + 0.5
    x, y = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    names = []
    for i in range(n):
        d0, tx, ty = rng.uniform(2.0, 4.0), rng.uniform(-0.4, 0.4), rng.uniform(-0.3, 0.3)
        depth = d0 / (1 - tx * x - ty * y)  # plane z = d0 + tx X + ty Y
        x0, y0 = rng.integers(0, w // 2), rng.integers(0, h // 2)
        box = (u > x0) & (u < x0 + w // 3) & (v > y0) & (v < y0 + h // 3)
        zbox = rng.uniform(0.8, 1.6)
        depth = np.where(box, zbox, depth).astype(np.float32)
        X, Y = x * depth, y * depth
        checker = ((np.floor(X * 4) + np.floor(Y * 4)) % 2).astype(np.float32)
        shade = np.clip(1.5 / depth, 0, 1)
        base = np.stack([0.3 + 0.5 * checker, 0.4 + 0.2 * checker, 0.6 - 0.3 * checker], -1)
        base[box] = [0.8, 0.3, 0.2]
        rgb = (255 * np.clip(base * shade[..., None] + 0.1, 0, 1)).astype(np.uint8)
        name = f"frame_{i:03d}"
        write_frame(root / name, rgb, depth, K, {"label_type": "synthetic", "seed": i, "world": "planes"})
        names.append(name)
    (root / "index.txt").write_text("\n".join(names) + "\n")
    return root


@pytest.fixture(scope="module")
def planes(tmp_path_factory):
    return make_planes_dataset(tmp_path_factory.mktemp("planes"))


def _cfg(data, out, **kw) -> TrainConfig:
    base = dict(model="optigeo-r18", data=[str(data)], out=str(out), steps=6, batch_size=4,
                lr_encoder=1e-3, lr_head=1e-3, amp="none", ckpt_every=1000, log_every=1,
                progress=False, seed=3, threads=1, loss={"local_num_patches": [4, 16, 64], "global_align_resolution": 24})
    base.update(kw)
    return TrainConfig.from_dict(base)


@pytest.mark.parametrize("field,value", [("steps", 0), ("batch_size", 0), ("amp", "fp8"), ("lr_head", -1.0),
                                         ("grad_clip", -1.0), ("device", "tpu")])
def test_config_rejects_bad_values(field, value, tmp_path):
    with pytest.raises(ValueError, match=field):
        _cfg(tmp_path, tmp_path / "o", **{field: value})


@pytest.mark.parametrize("loss,match", [({"weights": {"synthetic": {"transparent": -1}}}, "TermWeights.transparent"),
                                        ({"weights": {"synthetic": {"nope": 1}}}, "nope"),
                                        ({"trunc": 0}, "LossConfig.trunc"), ({"bogus": 1}, "bogus")])
def test_config_rejects_a_bad_loss_before_any_run_folder(loss, match, tmp_path):
    with pytest.raises(ValueError, match=match):
        _cfg(tmp_path, tmp_path / "o", loss=loss)
    assert not (tmp_path / "o").exists()


def test_config_rejects_unknown_model_and_fields(tmp_path):
    with pytest.raises(ValueError, match="optigeo-r18"):
        _cfg(tmp_path, tmp_path / "o", model="nope")
    with pytest.raises(ValueError, match="bogus"):
        TrainConfig.from_dict({"model": "optigeo-r18", "data": ["x"], "out": "o", "bogus": 1})


def test_resume_reproduces_uninterrupted_run(planes, tmp_path):
    full = train(_cfg(planes, tmp_path / "full", steps=6))
    half = train(_cfg(planes, tmp_path / "split", steps=3))
    assert half.final_step == 3
    with pytest.raises(FileExistsError):
        train(_cfg(planes, tmp_path / "split", steps=6))
    rest = train(_cfg(planes, tmp_path / "split", steps=6), resume=True)
    assert rest.start_step == 3 and rest.steps_run == [4, 5, 6]
    np.testing.assert_allclose(half.losses + rest.losses, full.losses, rtol=1e-6, atol=0)
    logged = [json.loads(line)["loss"] for line in (tmp_path / "split" / "losses.jsonl").read_text().splitlines()]
    np.testing.assert_allclose(logged, full.losses, rtol=1e-6)
    saved = json.loads((tmp_path / "split" / "config.json").read_text())
    assert saved["steps"] == 6 and saved["model"] == "optigeo-r18"
    assert (tmp_path / "split" / "tb").is_dir()


def test_resume_refuses_changed_config(planes, tmp_path):
    train(_cfg(planes, tmp_path / "o", steps=1))
    with pytest.raises(ValueError, match="lr_head"):
        train(_cfg(planes, tmp_path / "o", steps=2, lr_head=5e-4), resume=True)


def test_init_starts_from_a_checkpoints_weights(planes, tmp_path):
    """TrainConfig.init (a fine-tune) loads the weights only: with no learning rate the run
    ends where its init checkpoint was; another architecture or a missing file is refused."""
    import torch

    train(_cfg(planes, tmp_path / "a", steps=2))
    init = str(tmp_path / "a" / "last.pt")
    b = train(_cfg(planes, tmp_path / "b", steps=1, init=init, lr_encoder=0.0, lr_head=1e-12, weight_decay=0.0))
    assert b.start_step == 0 and b.steps_run == [1]  # a fresh run, not a resume
    wa = torch.load(init, weights_only=True)["model"]
    wb = torch.load(tmp_path / "b" / "last.pt", weights_only=True)["model"]
    params = [k for k in wa if "running_" not in k and "num_batches" not in k]  # BatchNorm statistics move
    assert len(params) > 50 and all(torch.allclose(wa[k], wb[k], atol=1e-6) for k in params)
    with pytest.raises(ValueError, match="TrainConfig.init"):
        train(_cfg(planes, tmp_path / "c", steps=1, init=init, model_overrides={"output": "metric"}))
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        train(_cfg(planes, tmp_path / "d", steps=1, init=str(tmp_path / "nope.pt")))
    assert not (tmp_path / "c").exists() and not (tmp_path / "d").exists()


def test_same_seed_same_losses_other_seed_differs(planes, tmp_path):
    a = train(_cfg(planes, tmp_path / "a", steps=2))
    b = train(_cfg(planes, tmp_path / "b", steps=2))
    c = train(_cfg(planes, tmp_path / "c", steps=2, seed=4))
    assert a.losses == b.losses
    assert a.losses != c.losses


def test_metric_scale_head_learns_metres(planes, tmp_path):
    """A metric model's scale head is trained by the metric scale loss: after 20 steps the
    predicted depth (z-shift from K, as `eval` does) is in metres within ~25 %, where the
    untrained scale was off by more than 1.5x on the first batch."""
    from optigeo.checkpoint import load_model
    from optigeo.frames import read_frame
    from optigeo.runtime import solve_shift

    loss = {"global_align_resolution": 24, "local_num_patches": [4, 16, 64],
            "weights": {"synthetic": dict(global_=1, local_4=1, local_16=0, local_64=0, normal=0, edge=0, mask=0,
                                          metric=1)}}
    res = train(_cfg(planes, tmp_path / "m", model="optigeo-ti8", steps=20, loss=loss,
                     model_overrides={"output": "metric", "dim_proj": 32, "head_widths": [16, 16, 16]}))
    assert res.terms[0]["metric"] > np.log(1.5) ** 2, res.terms[0]
    model = load_model(res.checkpoint)
    errors = []
    for i in range(4):
        f = read_frame(planes / f"frame_{i:03d}")
        out = model.infer(f.rgb)
        depth = out["depth"] + solve_shift(out["points"], f.K, np.ones_like(out["mask"]))
        errors.append(abs(np.log(np.median(f.depth / depth))))
    assert np.mean(errors) < np.log(1.25), errors


# The paper's weights (synthetic: normal 0.1, edge 1, mask 0.1): with MoGe's normalisation
# the angle terms no longer dominate the from-scratch gradient.
PAPER_LOSS = {"global_align_resolution": 24, "local_num_patches": [4, 16, 64]}
# L_rel (global + local) and the mask term only (the slow tenfold check, as measured before).
OVERFIT_LOSS = {"global_align_resolution": 24, "local_num_patches": [4, 16, 64],
                "weights": {"synthetic": dict(global_=1, local_4=1, local_16=1, local_64=0, normal=0, edge=0,
                                              mask=0.1)}}


def _global(res) -> np.ndarray:
    return np.array([t["global"] for t in res.terms])


def test_bf16_on_a_cpu_without_native_bf16_trains_in_fp32(planes, tmp_path, monkeypatch, capsys):
    """torch emulates bf16 on AVX2-only CPUs an order of magnitude slower than fp32: there a bf16 run
    is the fp32 run, bit for bit."""
    import optigeo.train as train_module
    monkeypatch.setattr(train_module, "native_cpu_bf16", lambda: False)
    asked = train(_cfg(planes, tmp_path / "bf16", steps=2, amp="bf16", device="cpu"))
    assert "no native bf16" in capsys.readouterr().err
    fp32 = train(_cfg(planes, tmp_path / "none", steps=2, amp="none", device="cpu"))
    assert not asked.bf16 and not fp32.bf16
    assert asked.losses == fp32.losses


def test_overfit_fast_clear_drop(planes, tmp_path):
    """40 steps on 8 frames with the paper's weights must at least halve the global loss
    (the slow test asks 10x)."""
    res = train(_cfg(planes, tmp_path / "o", steps=40, batch_size=8, amp="bf16", loss=PAPER_LOSS))
    assert res.bf16 == native_cpu_bf16()
    g = _global(res)
    assert g[-5:].mean() < 0.5 * g[:3].mean(), g


@pytest.mark.slow
def test_overfit_eight_frames_tenfold(planes, tmp_path):
    res = train(_cfg(planes, tmp_path / "o", steps=400, batch_size=8, amp="bf16", lr_halve_every=100,
                     loss=OVERFIT_LOSS))
    g = _global(res)
    assert g[-10:].mean() < 0.1 * g[:3].mean(), (g[:3], g[-10:])


if __name__ == "__main__":  # `python tests/test_train.py DIR [N]`: the toy set of train_overfit.json
    import sys
    from pathlib import Path

    target = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/toy_planes")
    target.mkdir(parents=True, exist_ok=True)
    make_planes_dataset(target, n=int(sys.argv[2]) if len(sys.argv) > 2 else 8)
    print(f"wrote {target}")
