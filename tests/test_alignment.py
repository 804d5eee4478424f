"""Alignment: depth scale/shift, residual-trimmed fit, point-map affine solvers (numpy vs torch)."""

import numpy as np
import pytest
import torch

from optigeo import alignment as A
from optigeo import torch_alignment as TA

torch.set_num_threads(1)  # 2 threads thrash on this shared 2-core machine


def _depth_pair(seed: int, n: int = 4000, a: float = 1.7, b: float = 0.35, noise: float = 0.0):
    rng = np.random.default_rng(seed)
    pred = rng.uniform(0.2, 1.0, n)
    target = a * pred + b + rng.normal(0, noise, n) if noise else a * pred + b
    mask = rng.random(n) > 0.2
    return pred, target, mask, rng


@pytest.mark.parametrize("fn", [A.scale_shift, A.trimmed_scale_shift])
def test_recovers_known_scale_shift_clean(fn):
    pred, target, mask, _ = _depth_pair(0)
    a, b = fn(pred, target, mask)
    assert abs(a - 1.7) < 1e-6 and abs(b - 0.35) < 1e-6


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_trimmed_beats_least_squares_on_background_leak(seed):
    pred, target, mask, rng = _depth_pair(seed, noise=0.005)
    valid = np.flatnonzero(mask)
    leak = rng.choice(valid, size=int(0.1 * valid.size), replace=False)
    corrupted = target.copy()
    corrupted[leak] += rng.uniform(1.0, 3.0, leak.size)   # sensor sees the wall behind the glass
    clean = np.ones_like(mask)
    truth = 1.7 * pred + 0.35

    def depth_err(ab):
        return np.abs(ab[0] * pred + ab[1] - truth)[clean].mean()

    e_ls = depth_err(A.scale_shift(pred, corrupted, mask))
    e_tr = depth_err(A.trimmed_scale_shift(pred, corrupted, mask, tau=0.1))
    assert e_tr * 5 <= e_ls, (e_tr, e_ls)


def test_trimmed_stats_and_tau_zero():
    pred, target, mask, rng = _depth_pair(5, noise=0.01)
    fit = A.trimmed_scale_shift_stats(pred, target, mask, tau=0.1)
    assert fit.n_valid == mask.sum()
    assert abs(fit.kept_fraction - 0.9) < 1e-3
    r = np.abs(A.scale_shift(pred, target, mask)[0] * pred[mask] + A.scale_shift(pred, target, mask)[1] - target[mask])
    assert fit.residual_quantile == pytest.approx(np.quantile(r, 0.9))
    assert A.trimmed_scale_shift(pred, target, mask, tau=0.0) == pytest.approx(A.scale_shift(pred, target, mask))


def test_degenerate_inputs_raise():
    pred, target, mask, _ = _depth_pair(0)
    with pytest.raises(ValueError, match="valid pixels"):
        A.scale_shift(pred, target, np.zeros_like(mask))
    with pytest.raises(ValueError, match="constant"):
        A.trimmed_scale_shift(np.full_like(pred, 0.5), target, mask)
    with pytest.raises(ValueError, match="tau"):
        A.trimmed_scale_shift(pred, target, mask, tau=1.0)
    nan_pred = np.full_like(pred, np.nan)
    with pytest.raises(ValueError):
        A.scale_shift(nan_pred, target, mask)


def test_torch_degenerate_fallback_is_finite():
    x = torch.rand(2, 50)
    m = torch.ones(2, 50, dtype=torch.bool)
    m[0] = False
    x[1] = 0.3
    a, b, ok = TA.scale_shift(x, x * 2, m)
    assert not ok.any() and torch.isfinite(a).all() and torch.isfinite(b).all()
    s, t, ok = TA.align_points_scale_shift(torch.rand(1, 10, 3), torch.rand(1, 10, 3), torch.zeros(1, 10))
    assert not ok.any() and float(s) == 0 and torch.isfinite(t).all()


def test_numpy_torch_depth_fits_agree():
    rng = np.random.default_rng(3)
    pred = rng.uniform(0.2, 1.0, (3, 40, 50))
    target = 2.0 * pred + 0.1 + rng.normal(0, 0.02, pred.shape)
    target[:, :5] += 2.0
    mask = rng.random(pred.shape) > 0.3
    a, b, ok = TA.scale_shift(torch.tensor(pred), torch.tensor(target), torch.tensor(mask))
    at, bt, okt = TA.trimmed_scale_shift(torch.tensor(pred), torch.tensor(target), torch.tensor(mask), tau=0.1)
    assert ok.all() and okt.all()
    for i in range(3):
        assert (float(a[i]), float(b[i])) == pytest.approx(A.scale_shift(pred[i], target[i], mask[i]), abs=1e-9)
        assert (float(at[i]), float(bt[i])) == pytest.approx(A.trimmed_scale_shift(pred[i], target[i], mask[i]), abs=1e-9)


def _points(seed: int, n: int = 100, outliers: int = 8):
    rng = np.random.default_rng(seed)
    q = rng.uniform(1, 3, (n, 3))
    p = (q - np.array([0.1, -0.2, 0.5])) / 2.0 + rng.normal(0, 0.01, (n, 3))
    p[:outliers] += rng.normal(0, 1, (outliers, 3))
    return p, q, 1.0 / q[:, 2]


@pytest.mark.parametrize("solver", A.SOLVERS)
@pytest.mark.parametrize("shift", A.SHIFT_MODES)
def test_point_alignment_exact_on_clean_data(solver, shift):
    rng = np.random.default_rng(1)
    q = rng.uniform(1, 3, (80, 3))
    t_true = np.array([0.0, 0.0, 0.4]) if shift == "z" else np.array([0.2, -0.1, 0.4])
    p = (q - t_true) / 1.5
    s, t = A.align_points_scale_shift(p, q, 1 / q[:, 2], trunc=1.0, shift=shift, solver=solver)
    assert s == pytest.approx(1.5, abs=1e-6) and np.allclose(t, t_true, atol=1e-6)


@pytest.mark.parametrize("solver", A.SOLVERS)
@pytest.mark.parametrize("shift", A.SHIFT_MODES)
@pytest.mark.parametrize("trunc", [None, 1.0, 0.05])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_point_alignment_numpy_torch_agree(solver, shift, trunc, dtype):
    """Same algorithm: float64 torch matches numpy tightly; float32 (training) within float32 noise."""
    ps, qs, ws = zip(*(_points(seed) for seed in range(3)))
    st, tt, ok = TA.align_points_scale_shift(*(torch.tensor(np.stack(v)).to(dtype) for v in (ps, qs, ws)),
                                             trunc=trunc, shift=shift, solver=solver)
    # IRLS near an L1 optimum amplifies rounding (1/|r| weights): bit-level summation-order
    # differences between numpy and torch grow to ~1e-5 over 30 iterations.
    tol = (1e-6 if solver == "anchored" else 1e-4) if dtype == torch.float64 else 5e-3
    assert ok.all()
    for i in range(3):
        s, t = A.align_points_scale_shift(ps[i], qs[i], ws[i], trunc=trunc, shift=shift, solver=solver)
        obj_np = A.truncated_l1_objective(ps[i], qs[i], ws[i], s, t, trunc)
        obj_t = A.truncated_l1_objective(ps[i], qs[i], ws[i], float(st[i]), tt[i].double().numpy(), trunc)
        assert obj_t == pytest.approx(obj_np, rel=tol)
        assert float(st[i]) == pytest.approx(s, rel=tol)
        assert np.allclose(tt[i].double().numpy(), t, atol=tol)


def test_anchored_is_the_anchored_optimum():
    """Brute force over all (anchor, breakpoint) pairs equals the anchored search (shift z: exact problem)."""
    p, q, w = _points(7, n=25, outliers=3)
    s, t = A.align_points_scale_shift(p, q, w, trunc=1.0, shift="z", solver="anchored")
    best = np.inf
    for j in range(25):
        pa, qa = p[j] * [0, 0, 1], q[j] * [0, 0, 1]
        for i in range(25):
            for c in range(3):
                den = p[i, c] - pa[c]
                if den != 0:
                    sc = (q[i, c] - qa[c]) / den
                    best = min(best, A.truncated_l1_objective(p, q, w, sc, qa - sc * pa, 1.0))
    assert A.truncated_l1_objective(p, q, w, s, t, 1.0) == pytest.approx(best, rel=1e-9)


@pytest.mark.parametrize("solver", A.SOLVERS)
def test_point_alignment_gradients_flow(solver):
    ps, qs, ws = zip(*(_points(seed, outliers=0) for seed in range(2)))
    p = torch.tensor(np.stack(ps)).float().requires_grad_(True)
    s, t, ok = TA.align_points_scale_shift(p, torch.tensor(np.stack(qs)).float(), torch.tensor(np.stack(ws)).float(),
                                           solver=solver)
    (s.sum() + t.sum()).backward()
    assert torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0


def test_unknown_solver_and_shift_raise():
    p, q, w = _points(0)
    with pytest.raises(ValueError, match="anchored"):
        A.align_points_scale_shift(p, q, w, solver="magic")
    with pytest.raises(ValueError, match="xyz"):
        TA.align_points_scale_shift(torch.tensor(p[None]), torch.tensor(q[None]), torch.tensor(w[None]), shift="xy")
