"""Metrics: hand-computed depth metrics, Depth Pro boundary F1 vs a loop reference, radius F1, regions."""

import math

import numpy as np
import pytest

from optigeo import metrics as M


def test_depth_metrics_hand_computed():
    pred = np.array([[1.0, 2.0], [3.0, 4.0]])
    gt = np.array([[1.0, 2.0], [2.0, 5.0]])
    out = M.depth_metrics(pred, gt, None, align="none")
    assert out["abs_rel"] == pytest.approx((0 + 0 + 0.5 + 0.2) / 4)
    assert out["rmse"] == pytest.approx(math.sqrt(0.5))
    assert out["mae"] == pytest.approx(0.5)
    assert out["delta_1.05"] == 0.5 and out["delta_1.10"] == 0.5
    assert out["delta_1.25"] == 0.5          # ratios 1, 1, 1.5, 1.25 (not < 1.25)
    d = [0.0, 0.0, math.log(1.5), math.log(0.8)]
    mean = sum(d) / 4
    assert out["silog"] == pytest.approx(100 * math.sqrt(sum(x * x for x in d) / 4 - mean * mean))
    assert set(out) == set(M.DEPTH_KEYS)


@pytest.mark.parametrize("align,pred_fn", [("scale", lambda g: g / 3.0), ("scale_shift", lambda g: (g - 1.0) / 3.0)])
def test_alignment_modes_make_perfect_predictions_exact(align, pred_fn):
    gt = np.random.default_rng(0).uniform(1.5, 4.0, (20, 30))
    out = M.depth_metrics(pred_fn(gt), gt, np.ones_like(gt, bool), align=align)
    assert out["abs_rel"] < 1e-12 and out["rmse"] < 1e-12 and out["delta_1.05"] == 1.0


def test_invalid_gt_excluded_and_unknown_align():
    rng = np.random.default_rng(1)
    gt = rng.uniform(1, 3, (10, 10))
    pred = gt * (1 + rng.normal(0, 0.05, gt.shape))
    ref = M.depth_metrics(pred[1:], gt[1:], None, align="none")
    gt2, pred2 = gt.copy(), pred.copy()
    gt2[0, :3] = [0.0, np.inf, np.nan]
    gt2[0, 3:] = np.nan
    pred2[0] = 100.0
    assert M.depth_metrics(pred2, gt2, None, align="none") == pytest.approx(ref)
    with pytest.raises(ValueError, match="scale_shift, scale, none"):
        M.depth_metrics(pred, gt, None, align="median")
    with pytest.raises(ValueError, match="no valid pixel"):
        M.depth_metrics(pred, gt, np.zeros_like(gt, bool))


def test_region_metrics_shares_alignment():
    rng = np.random.default_rng(2)
    gt = rng.uniform(1, 3, (16, 16))
    pred = 0.5 * gt + 0.2 + rng.normal(0, 0.01, gt.shape)
    trans = np.zeros_like(gt, bool)
    trans[4:8, 4:8] = True
    out = M.region_metrics(pred, gt, {"all": np.ones_like(trans), "transparent": trans, "opaque": ~trans})
    assert set(out) == {"all", "transparent", "opaque"}
    assert out["all"] == pytest.approx(M.depth_metrics(pred, gt, None, align="scale_shift"))
    out_empty = M.region_metrics(pred, gt, {"mirror": np.zeros_like(trans)})
    assert all(math.isnan(v) for v in out_empty["mirror"].values())


def _boundary_f1_reference(pred, gt):
    """Loop-based re-implementation of Depth Pro's SI boundary F1 from its definition."""
    H, W = gt.shape
    thresholds = [1.05 + i * (0.20 / 9) for i in range(10)]
    total = 0.0
    for t in thresholds:
        rs, ps = [], []
        for dy, dx in [(0, -1), (-1, 0), (0, 1), (1, 0)]:   # neighbour offsets, four directions
            tp = n_p = n_g = 0
            for i in range(H):
                for j in range(W):
                    i2, j2 = i + dy, j + dx
                    if not (0 <= i2 < H and 0 <= j2 < W):
                        continue
                    # edge: the neighbour is closer by factor t in inverse depth (= farther pixel here)
                    e_p = (1 / pred[i2, j2]) > t * (1 / pred[i, j])
                    e_g = (1 / gt[i2, j2]) > t * (1 / gt[i, j])
                    tp += e_p and e_g
                    n_p += e_p
                    n_g += e_g
            rs.append(tp / max(n_g, 1))
            ps.append(tp / max(n_p, 1))
        r, p = sum(rs) / 4, sum(ps) / 4
        f1 = 0.0 if r + p == 0 else 2 * r * p / (r + p)
        total += t * f1
    return total / sum(thresholds)


def _blocky(seed, h=14, w=17):
    rng = np.random.default_rng(seed)
    d = np.full((h, w), 4.0)
    for _ in range(4):
        i, j = rng.integers(0, h - 3), rng.integers(0, w - 3)
        d[i:i + rng.integers(2, 6), j:j + rng.integers(2, 6)] = rng.uniform(1.0, 3.5)
    return d


def test_boundary_f1_perfect_and_scale_invariant():
    gt = _blocky(0)
    assert M.boundary_f1(gt, gt) == pytest.approx(1.0)
    assert M.boundary_f1(3.7 * gt, gt) == pytest.approx(1.0)
    assert M.boundary_f1(np.full_like(gt, 2.0), gt) == 0.0


@pytest.mark.parametrize("seed", range(4))
def test_boundary_f1_matches_loop_reference(seed):
    gt = _blocky(seed)
    rng = np.random.default_rng(100 + seed)
    pred = _blocky(seed + 50) * rng.uniform(0.97, 1.03, gt.shape)
    ours = M.boundary_f1(pred, gt)
    assert 0.0 < ours < 1.0
    assert ours == pytest.approx(_boundary_f1_reference(pred, gt), abs=1e-12)


def _radius_reference(pred, gt, mask, r):
    H, W = gt.shape
    ts = [0.05 + k * 0.2 / 9 for k in range(10)]
    num = 0.0
    for t in ts:
        tp = n_p = n_g = 0
        for i in range(r, H - r):
            for j in range(r, W - r):
                if not mask[i, j]:
                    continue
                for di in range(-r, r + 1):
                    for dj in range(-r, r + 1):
                        if di * di + dj * dj > r * r or not mask[i + di, j + dj]:
                            continue
                        lp = pred[i + di, j + dj] / pred[i, j] > 1 + t
                        lg = gt[i + di, j + dj] / gt[i, j] > 1 + t
                        tp += lp and lg
                        n_p += lp
                        n_g += lg
        p, rc = tp / max(n_p, 1e-12), tp / max(n_g, 1e-12)
        num += t * (2 * p * rc / max(p + rc, 1e-12))
    return num / sum(ts)


@pytest.mark.parametrize("radius", [1, 2])
def test_boundary_f1_radius(radius):
    gt = _blocky(3)
    mask = np.ones_like(gt, bool)
    mask[5, 5:9] = False
    assert M.boundary_f1_radius(gt, gt, mask, radius) == pytest.approx(1.0)
    pred = _blocky(9) * np.random.default_rng(4).uniform(0.97, 1.03, gt.shape)
    assert M.boundary_f1_radius(pred, gt, mask, radius) == pytest.approx(_radius_reference(pred, gt, mask, radius), abs=1e-12)
