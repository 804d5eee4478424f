"""Losses: zero at an exact affine copy, positive otherwise, empty-mask safety, gradients, config."""

import dataclasses

import numpy as np
import pytest
import torch

from optigeo import geometry as G
from optigeo import losses as L

torch.set_num_threads(1)  # 2 threads thrash on this shared 2-core machine
H, W = 160, 192
K = G.intrinsics_from_fov(W, H, fov_x_deg=60)
FOCAL = float(K[0, 0])


def _gt(B: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    yy, xx = np.mgrid[0:H, 0:W]
    maps = []
    for b in range(B):
        d = 2.0 + 0.5 * np.sin(xx / (9.0 + b)) + 0.3 * np.cos(yy / 7.0)
        d[40:90, 60:120] = 1.2 + 0.1 * b       # a box in front: depth edges
        maps.append(G.depth_to_points(d.astype(np.float32), K))
    mask = torch.ones(B, H, W, dtype=torch.bool)
    mask[:, :6] = False
    return torch.tensor(np.stack(maps)), mask


def _logits(mask):
    return torch.where(mask, 40.0, -40.0)


@pytest.mark.parametrize("shift,cfg", [((0.0, 0.0, 0.7), L.LossConfig()),
                                       ((0.3, -0.2, 0.7), L.LossConfig(global_shift="xyz"))])
def test_zero_for_exact_affine_copy(shift, cfg):
    gt, mask = _gt()
    pred = (gt - torch.tensor(shift)) / 0.5
    loss, terms = L.total_loss(pred, _logits(mask), gt, mask, "synthetic", FOCAL, cfg,
                               generator=torch.Generator().manual_seed(0))
    assert set(terms) == {"global", "local_4", "local_16", "local_64", "normal", "edge", "mask", "total"}
    for k, v in terms.items():
        assert float(v) < 1e-5, (k, float(v))


def test_positive_for_wrong_geometry_and_gradients_flow():
    gt, mask = _gt()
    torch.manual_seed(0)
    pred = (gt * 2.0 + 0.05 * torch.randn_like(gt)).requires_grad_(True)
    logits = torch.zeros_like(mask, dtype=torch.float32, requires_grad=True)
    loss, terms = L.total_loss(pred, logits, gt, mask, "synthetic", FOCAL, L.LossConfig(),
                               generator=torch.Generator().manual_seed(0))
    for k in ("global", "local_4", "local_16", "local_64", "normal", "edge", "mask"):
        assert float(terms[k]) > 1e-3, k
    loss.backward()
    assert torch.isfinite(pred.grad).all() and pred.grad.abs().sum() > 0
    assert torch.isfinite(logits.grad).all() and logits.grad.abs().sum() > 0


def test_empty_mask_is_finite_with_zero_grad():
    gt, mask = _gt()
    mask[:] = False
    gt[0, :10] = torch.inf
    pred = torch.randn(2, H, W, 3, requires_grad=True)
    loss, terms = L.total_loss(pred, torch.zeros(2, H, W), gt, mask, "synthetic", FOCAL)
    loss.backward()
    assert torch.isfinite(loss) and all(torch.isfinite(v) for v in terms.values())
    assert torch.isfinite(pred.grad).all() and float(pred.grad.abs().sum()) == 0.0


def test_bf16_autocast_safe():
    gt, mask = _gt()
    pred = (gt * 1.5 + 0.01).bfloat16().requires_grad_(True)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        loss, _ = L.total_loss(pred, torch.zeros(2, H, W, dtype=torch.bfloat16), gt, mask, "sfm", FOCAL)
    loss.backward()
    assert loss.dtype == torch.float32 and torch.isfinite(loss) and torch.isfinite(pred.grad.float()).all()


def test_label_types_select_terms_and_mixed_batch():
    gt, mask = _gt()
    pred = gt * 1.1 + 0.02
    _, t_lidar = L.total_loss(pred, _logits(mask), gt, mask, "lidar", FOCAL)
    assert set(t_lidar) == {"global", "local_4", "total"}
    _, t_sfm = L.total_loss(pred, _logits(mask), gt, mask, "sfm", FOCAL)
    assert "local_16" in t_sfm and "local_64" not in t_sfm
    Kt = torch.tensor(K, dtype=torch.float32).expand(2, 3, 3)
    loss, t_mix = L.total_loss(pred, _logits(mask), gt, mask, ["synthetic", "lidar"], Kt)
    assert "local_64" in t_mix and torch.isfinite(loss)
    with pytest.raises(ValueError, match="synthetic"):
        L.total_loss(pred, _logits(mask), gt, mask, "stereo", FOCAL)


def test_same_seed_same_loss():
    gt, mask = _gt()
    pred = gt * 1.3 + 0.03 * torch.randn(gt.shape, generator=torch.Generator().manual_seed(1))
    runs = [L.total_loss(pred, _logits(mask), gt, mask, "synthetic", FOCAL,
                         generator=torch.Generator().manual_seed(7))[0] for _ in range(2)]
    assert torch.equal(runs[0], runs[1])


def test_anchored_solver_in_losses_zero_at_exact_copy():
    """The MoGe solver runs inside the losses too (small alignment grids to stay fast on CPU)."""
    gt, mask = _gt(1)
    pred = (gt - torch.tensor([0.0, 0.0, 0.4])) / 2.0
    cfg = L.LossConfig(solver="anchored", global_align_resolution=12, local_align_resolutions=(6, 6, 4),
                       local_num_patches=(4, 8, 16))
    _, terms = L.total_loss(pred, _logits(mask), gt, mask, "synthetic", FOCAL, cfg,
                            generator=torch.Generator().manual_seed(0))
    assert all(float(v) < 1e-5 for v in terms.values())


@pytest.mark.parametrize("field,value", [("trunc", 0.0), ("global_align_resolution", 1), ("solver", "lbfgs"),
                                         ("local_num_patches", (16, 256)), ("mask_loss", "focal"),
                                         ("global_shift", "xy"), ("min_patch_points", 1)])
def test_config_validation_names_field(field, value):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(L.LossConfig(), **{field: value})
    with pytest.raises(ValueError, match="normal"):
        L.TermWeights(normal=-1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        L.LossConfig().trunc = 2.0


def test_collapsed_prediction_does_not_escape_the_global_loss():
    gt, mask = _gt()
    pred = torch.ones_like(gt, requires_grad=True)  # constant: no affine fit exists
    loss, _ = L.global_loss(pred, gt, mask, L.LossConfig())
    assert torch.all(loss > 1e-3)
    loss.sum().backward()
    assert pred.grad.abs().sum() > 0
