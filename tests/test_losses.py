"""Losses: each term's value pinned on small hand-computed cases (so a wrong formula
fails), zero / floor at an exact affine copy, empty-mask safety, gradients, config."""

import dataclasses
import math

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


BETA = math.radians(3.0)


def _smooth(x: float) -> float:
    """The Huber-smoothed angle at beta = 3 deg, by hand."""
    return 0.5 * x * x / BETA if x < BETA else x - 0.5 * BETA


def _grid_points(h: int, w: int, z) -> torch.Tensor:
    """(1, h, w, 3) points (u, v, z(u, v)) on an integer grid: easy angles by hand."""
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    return torch.stack([u, v, z(u, v)], -1)[None]


# --------------------------------------------------------------- values by hand


def _two_depth_case() -> tuple[torch.Tensor, torch.Tensor]:
    """(pred, gt) 4x4 (focal 4): left half at z = 1, right half at z = 4; pred is gt with
    +0.1 m in z at (0, 0) and +0.4 m at (0, 3), off the 2x2 alignment grid (1|3, 1|3)."""
    K = np.array([[4.0, 0, 2], [0, 4.0, 2], [0, 0, 1]])
    depth = np.where(np.arange(4)[None, :] < 2, 1.0, 4.0) * np.ones((4, 1))
    gt = torch.tensor(G.depth_to_points(depth.astype(np.float32), K))[None]
    pred = gt.clone()
    pred[0, 0, 0, 2] += 0.1
    pred[0, 0, 3, 2] += 0.4
    return pred, gt


def test_global_loss_value_weights_by_inverse_depth():
    """The two-depth case: the 2x2 alignment grid is exact, so s* = 1, t* = 0 and the loss
    is the 1/z-weighted L1 error elsewhere: (0.1/1 + 0.4/4) / 16."""
    pred, gt = _two_depth_case()
    cfg = L.LossConfig(global_align_resolution=2)
    loss, scale = L.global_loss(pred, gt, torch.ones(1, 4, 4, dtype=torch.bool), cfg)
    assert float(scale[0]) == pytest.approx(1.0, abs=1e-6)
    assert float(loss[0]) == pytest.approx((0.1 / 1 + 0.4 / 4) / 16, rel=1e-4)


def test_transparent_weight_scales_the_global_error_on_transparent_pixels_of_its_label_type():
    """The two-depth case with (0, 3) transparent: TermWeights.transparent = 3 for the
    synthetic row gives (0.1/1 + 3 * 0.4/4) / 16; the sensor row keeps 1 (its glass depth
    is the sensor's error), and no mask gives the paper's loss."""
    pred, gt = _two_depth_case()
    mask = torch.ones(1, 4, 4, dtype=torch.bool)
    glass = torch.zeros(1, 4, 4, dtype=torch.bool)
    glass[0, 0, 3] = True
    weights = L.override_weights({"synthetic": {"transparent": 3.0}, "sensor": {}})
    cfg = L.LossConfig(global_align_resolution=2, weights=weights)

    def global_term(label_type, transparent):
        _, terms = L.total_loss(pred, _logits(mask), gt, mask, label_type, 4.0, cfg,
                                torch.Generator().manual_seed(0), gt_transparent=transparent)
        return float(terms["global"])

    assert global_term("synthetic", glass) == pytest.approx((0.1 / 1 + 3 * 0.4 / 4) / 16, rel=1e-4)
    assert global_term("sensor", glass) == pytest.approx((0.1 / 1 + 0.4 / 4) / 16, rel=1e-4)
    assert global_term("synthetic", None) == pytest.approx((0.1 / 1 + 0.4 / 4) / 16, rel=1e-4)
    with pytest.raises(ValueError, match="TermWeights.transparent"):
        L.TermWeights(transparent=-1.0)


def test_confidence_makes_the_pixels_the_model_gets_wrong_mask_negatives():
    """The two-depth case with (0, 3) predicted 30% too far: TermWeights.confidence = 0.2 for
    the synthetic row makes that pixel (and only it: (0, 0) is 10% off) a negative of the mask
    loss; 0 (the paper's mask, and the sensor row) keeps every labelled pixel a positive."""
    pred, gt = _two_depth_case()
    pred[0, 0, 3, 2] += 0.8  # 1.2 m off at 4 m
    mask = torch.ones(1, 4, 4, dtype=torch.bool)
    cfg = L.LossConfig(global_align_resolution=2,
                       weights=L.override_weights({"synthetic": {"confidence": 0.2}, "sensor": {}}))

    def mask_term(label_type):
        logits = torch.full((1, 4, 4), 5.0)
        _, terms = L.total_loss(pred, logits, gt, mask, label_type, 4.0, cfg, torch.Generator().manual_seed(0))
        return float(terms["mask"])

    sure, wrong = math.log1p(math.exp(-5.0)), 5.0 + math.log1p(math.exp(-5.0))  # BCE of logit 5 at 1 / at 0
    assert mask_term("synthetic") == pytest.approx((15 * sure + wrong) / 16, rel=1e-5)
    assert mask_term("rehabilitated") == pytest.approx(sure, rel=1e-5)  # default: confidence 0
    with pytest.raises(ValueError, match="TermWeights.confidence"):
        L.TermWeights(confidence=float("nan"))


def test_point_losses_are_invariant_to_scene_scale():
    """The 1/z weights make the global and local terms unitless: the same scene and error
    three times as far (everything x3) give the same values (without them, 3x the loss)."""
    gt, mask = _gt(1)
    pred = gt * 1.4 + 0.05 * torch.randn(gt.shape, generator=torch.Generator().manual_seed(3))
    cfg = L.LossConfig()
    g1, _ = L.global_loss(pred, gt, mask, cfg)
    g3, _ = L.global_loss(3 * pred, 3 * gt, mask, cfg)
    assert float(g1[0]) > 1e-2 and float(g3[0]) == pytest.approx(float(g1[0]), rel=1e-3)
    for level in L.LEVELS:
        l1, l3 = (L.local_loss(c * pred, c * gt, mask, torch.tensor([FOCAL]), level, cfg,
                               generator=torch.Generator().manual_seed(5)) for c in (1.0, 3.0))
        assert float(l1[0]) > 1e-3 and float(l3[0]) == pytest.approx(float(l1[0]), rel=1e-3), level


def test_patch_radius_value():
    """r = alpha z sqrt(W^2 + H^2) / (2 f), alpha = 1/level: 2 m, 30x40 image, f = 25, level 4."""
    r = L.patch_radius(torch.tensor(2.0), 25.0, 30, 40, 4)
    assert float(r) == pytest.approx(2.0 * 50.0 / (2 * 25.0) / 4, rel=1e-6)  # 0.5 m


def test_local_sphere_excludes_the_background_step():
    """Every 4th column is a background 1 m behind a plane at 2 m. At level 4 the sphere
    (0.35 m at 2 m, 0.53 m at 3 m) never mixes the two, and the prediction is exact on the
    plane and exactly scaled (x1.2) on the background: each patch aligns exactly, loss 0.
    A sphere 8x too large mixes them: no single affine map fits, the loss is > 0."""
    h = w = 32
    K = np.array([[32.0, 0, 16], [0, 32.0, 16], [0, 0, 1]])
    depth = np.full((h, w), 2.0, np.float32)
    bg = (np.arange(w) % 4 == 0)[None].repeat(h, 0)
    depth[bg] = 3.0
    gt = torch.tensor(G.depth_to_points(depth, K))[None]
    pred = torch.where(torch.tensor(bg)[None, ..., None], 1.2 * gt, gt)
    mask = torch.ones(1, h, w, dtype=torch.bool)
    cfg = L.LossConfig(local_num_patches=(64, 16, 16))
    _, gscale = L.global_loss(pred, gt, mask, cfg)
    loss = L.local_loss(pred, gt, mask, torch.tensor([32.0]), 4, cfg, gscale,
                        generator=torch.Generator().manual_seed(0))
    assert float(loss[0]) < 1e-5
    # the same frame with the background 0.2 m behind (inside the sphere) cannot align
    depth[bg] = 2.2
    gt2 = torch.tensor(G.depth_to_points(depth, K))[None]
    pred2 = torch.where(torch.tensor(bg)[None, ..., None], 1.2 * gt2, gt2)
    loss2 = L.local_loss(pred2, gt2, mask, torch.tensor([32.0]), 4, cfg, gscale,
                         generator=torch.Generator().manual_seed(0))
    assert float(loss2[0]) > 1e-2


def test_edge_loss_value_normalised_and_clamped():
    """pred tilts every horizontal difference by 30 deg and keeps the vertical ones (0 deg,
    clamped up to 0.1 deg): (smooth(30) + smooth(0.1)) / (2 max(H, W)); a reversed
    direction (180 deg) is clamped to 90 deg."""
    h, w = 3, 4
    gt = _grid_points(h, w, lambda u, v: torch.full_like(u, 5.0))
    theta = math.radians(30.0)
    pred = _grid_points(h, w, lambda u, v: 5.0 + u * math.tan(theta))
    mask = torch.ones(1, h, w, dtype=torch.bool)
    expected = (_smooth(theta) + _smooth(math.radians(0.1))) / (2 * max(h, w))
    assert float(L.edge_loss(pred, gt, mask)[0]) == pytest.approx(expected, rel=1e-4)
    mirrored = gt * torch.tensor([-1.0, 1.0, 1.0])  # every horizontal difference reversed
    expected = (_smooth(math.pi / 2) + _smooth(math.radians(0.1))) / (2 * max(h, w))
    assert float(L.edge_loss(mirrored, gt, mask)[0]) == pytest.approx(expected, rel=1e-4)


def test_normal_loss_value_normalised_and_clamped():
    """A plane tilted by 20 deg against a flat one: all four triangle normals of every quad
    are 20 deg off: 4 smooth(20) / (4 max(H, W)); identical planes sit at the 1 deg floor."""
    h, w = 3, 5
    gt = _grid_points(h, w, lambda u, v: torch.full_like(u, 5.0))
    theta = math.radians(20.0)
    pred = _grid_points(h, w, lambda u, v: 5.0 + u * math.tan(theta))
    mask = torch.ones(1, h, w, dtype=torch.bool)
    assert float(L.normal_loss(pred, gt, mask)[0]) == pytest.approx(_smooth(theta) / max(h, w), rel=1e-4)
    assert float(L.normal_loss(gt, gt, mask)[0]) == pytest.approx(_smooth(math.radians(1.0)) / max(h, w), rel=1e-4)
    # a quad with an invalid corner drops only the triangles that use it
    mask[0, 0, 0] = False
    assert float(L.normal_loss(pred, gt, mask)[0]) == pytest.approx(_smooth(theta) / max(h, w), rel=1e-4)


def test_mask_loss_known_pixels_only():
    """Positives (label has depth) and negatives (sky) are scored; holes are ignored however
    confident the prediction is there. BCE on logits: softplus(-x) for 1, softplus(x) for 0."""
    logits = torch.tensor([[[2.0, -1.0, 9.0, 9.0]]])
    pos = torch.tensor([[[True, False, False, False]]])
    sky = torch.tensor([[[False, True, False, False]]])  # last two: holes (NaN / 0)
    sp = lambda x: math.log1p(math.exp(x))  # noqa: E731
    expected = (sp(-2.0) + sp(-1.0)) / 2
    assert float(L.mask_loss(logits, pos, sky)[0]) == pytest.approx(expected, rel=1e-5)
    expected_l2 = ((1 - 1 / (1 + math.exp(-2.0))) ** 2 + (1 / (1 + math.exp(1.0))) ** 2) / 2
    assert float(L.mask_loss(logits, pos, sky, "l2")[0]) == pytest.approx(expected_l2, rel=1e-5)


def test_total_loss_mask_term_ignores_label_holes():
    """Through total_loss: holes in a label (0 / NaN depth) change nothing in the mask term."""
    gt, mask = _gt(1)
    sky = torch.zeros_like(mask)
    sky[:, :3] = True
    holes = ~mask & ~sky
    logits = torch.where(mask, 3.0, -3.0)
    cfg = L.LossConfig()
    _, a = L.total_loss(gt, logits, gt, mask, "synthetic", FOCAL, cfg, torch.Generator().manual_seed(0), gt_sky=sky)
    _, b = L.total_loss(gt, torch.where(holes, 9.0, logits), gt, mask, "synthetic", FOCAL, cfg,
                        torch.Generator().manual_seed(0), gt_sky=sky)
    assert float(a["mask"]) == pytest.approx(math.log1p(math.exp(-3.0)), rel=1e-5)
    assert float(b["mask"]) == pytest.approx(float(a["mask"]), rel=1e-6)


def test_metric_scale_loss_value_and_gradient():
    """(log s*)^2 per sample, gradient only into the log-scale, pulling it by log s*."""
    log_scale = torch.tensor([0.3, -0.1, 0.5], requires_grad=True)
    s_star = torch.tensor([2.0, 0.5, 0.0])  # 0 = alignment failed
    loss = L.metric_scale_loss(log_scale, s_star)
    np.testing.assert_allclose(loss.detach().numpy(), [math.log(2) ** 2, math.log(0.5) ** 2, 0.0], rtol=1e-6)
    loss.sum().backward()
    np.testing.assert_allclose(log_scale.grad.numpy(), [-2 * math.log(2), -2 * math.log(0.5), 0.0], rtol=1e-6)


def test_metric_term_in_total_loss():
    """A metric prediction 2x too small: the global term is blind to it, the metric one is not."""
    gt, mask = _gt(1)
    log_scale = torch.tensor([0.0], requires_grad=True)
    pred = 0.5 * gt * log_scale.exp()
    loss, terms = L.total_loss(pred, _logits(mask), gt, mask, "synthetic", FOCAL, L.LossConfig(),
                               torch.Generator().manual_seed(0), log_scale=log_scale)
    assert float(terms["global"]) < 1e-5
    assert float(terms["metric"]) == pytest.approx(math.log(2.0) ** 2, rel=1e-3)
    loss.backward()
    assert float(log_scale.grad[0]) < -1.0  # descending raises the scale towards 2x
    _, t_sfm = L.total_loss(pred, _logits(mask), gt, mask, "sfm", FOCAL, log_scale=log_scale)
    assert "metric" not in t_sfm  # sfm labels carry no metric scale
    _, t_affine = L.total_loss(pred, _logits(mask), gt, mask, "synthetic", FOCAL)
    assert "metric" not in t_affine  # no scale head, no metric term


def test_edge_term_does_not_dominate_on_millimetre_noise():
    """The paper's weights on 3 mm of point noise: the edge term stays a minor part of the
    total (un-normalised, it was ~85 % of it)."""
    gt, mask = _gt(1)
    pred = gt + 0.003 * torch.randn(gt.shape, generator=torch.Generator().manual_seed(2))
    _, t = L.total_loss(pred, _logits(mask), gt, mask, "synthetic", FOCAL, L.LossConfig(),
                        torch.Generator().manual_seed(0))
    w = L.DEFAULT_WEIGHTS["synthetic"]
    assert w.edge * float(t["edge"]) < 0.25 * float(t["total"]), {k: float(v) for k, v in t.items()}
    assert w.normal * float(t["normal"]) < 0.25 * float(t["total"])


@pytest.mark.parametrize("shift,cfg", [((0.0, 0.0, 0.7), L.LossConfig()),
                                       ((0.3, -0.2, 0.7), L.LossConfig(global_shift="xyz"))])
def test_zero_for_exact_affine_copy(shift, cfg):
    gt, mask = _gt()
    pred = (gt - torch.tensor(shift)) / 0.5
    loss, terms = L.total_loss(pred, _logits(mask), gt, mask, "synthetic", FOCAL, cfg,
                               generator=torch.Generator().manual_seed(0))
    assert set(terms) == {"global", "local_4", "local_16", "local_64", "normal", "edge", "mask", "total"}
    # the angle terms sit at their clamp floors (zero gradient), everything else at 0
    floor = {"normal": _smooth(L.NORMAL_ANGLE_RANGE[0]) / max(H, W),
             "edge": 2 * _smooth(L.EDGE_ANGLE_RANGE[0]) / (2 * max(H, W))}
    for k, v in terms.items():
        if k in floor:
            assert float(v) == pytest.approx(floor[k], rel=1e-4), k
        elif k != "total":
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
    assert all(float(terms[k]) < 1e-5 for k in ("global", "local_4", "local_16", "local_64", "mask"))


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


def test_weight_overrides_change_only_the_given_terms_of_the_default_row():
    # a fine-tune that turns off the costly terms of rehabilitated labels must not turn on
    # the level-64 patches that row never had (TermWeights' own default is 1)
    w = L.override_weights({"rehabilitated": {"local_4": 0, "local_16": 0, "normal": 0, "edge": 0}})
    assert w["rehabilitated"] == L.TermWeights(1, 0, 0, 0, 0, 0, 0.1, 1)
    assert w["synthetic"] == L.DEFAULT_WEIGHTS["synthetic"] and w["sensor"] == L.DEFAULT_WEIGHTS["sensor"]
    assert L.override_weights({"custom": {"edge": 0}})["custom"] == L.TermWeights(edge=0)
    with pytest.raises(ValueError, match=r"loss.weights\['sensor'\].*bogus"):
        L.override_weights({"sensor": {"bogus": 1}})
