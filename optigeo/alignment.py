"""Scale/shift alignment in numpy (no torch): depth least squares, the paper's
residual-trimmed fit, and the MoGe-style point-map affine alignment.

Depth fits solve ``min_{a,b} sum (a * pred + b - target)^2`` over the valid set
(mask & finite pred & finite target). Degenerate input (fewer than 2 valid
pixels, or constant pred on the valid set) raises ValueError; nothing returns
NaN silently.

The point-map alignment (used by the losses; torch twin in
``optigeo.torch_alignment``) solves the truncated weighted L1 problem
``min_{s,t} sum_i min(trunc, w_i * ||s p_i + t - q_i||_1)`` with two solvers:
``anchored`` reproduces MoGe's anchored weighted-median search (exact for the
anchored problem); ``irls`` is an iteratively reweighted least-squares solver
that is O(n) instead of O(n^2) (see the report for the measured comparison).
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np

ShiftMode = Literal["xyz", "z"]
Solver = Literal["anchored", "irls"]
SHIFT_MODES: tuple[str, ...] = ("xyz", "z")
SOLVERS: tuple[str, ...] = ("anchored", "irls")


class TrimmedFit(NamedTuple):
    """Residual-trimmed fit: target ~ a * pred + b.

    kept_fraction: |Omega_r| / |Omega_s|; residual_quantile: Q_{1-tau} of the
    initial absolute residuals (target units); n_valid: |Omega_s|.
    """

    a: float
    b: float
    kept_fraction: float
    residual_quantile: float
    n_valid: int


def _valid_pairs(pred: np.ndarray, target: np.ndarray, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(pred)
    target = np.asarray(target)
    if pred.shape != target.shape:
        raise ValueError(f"pred/target: shapes differ, {pred.shape} vs {target.shape}")
    valid = np.isfinite(pred) & np.isfinite(target)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != pred.shape:
            raise ValueError(f"mask: shape {mask.shape} does not match pred {pred.shape}")
        valid &= mask
    return pred[valid].astype(np.float64), target[valid].astype(np.float64)


def _lstsq_ab(x: np.ndarray, y: np.ndarray, what: str) -> tuple[float, float]:
    if x.size < 2:
        raise ValueError(f"{what}: need >= 2 valid pixels (mask & finite pred & finite target), got {x.size}")
    mx, my = x.mean(), y.mean()
    dx = x - mx
    var = float(dx @ dx)
    if var <= 1e-12 * max(1.0, mx * mx) * x.size:
        raise ValueError(f"{what}: pred is constant on the valid set (value {mx:.6g}); scale is undefined")
    a = float(dx @ (y - my)) / var
    return a, float(my - a * mx)


def scale_shift(pred: np.ndarray, target: np.ndarray, mask: np.ndarray | None = None) -> tuple[float, float]:
    """Least-squares (a, b) with target ~ a * pred + b over valid pixels (any shape)."""
    x, y = _valid_pairs(pred, target, mask)
    return _lstsq_ab(x, y, "scale_shift")


def scale_only(pred: np.ndarray, target: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Least-squares scale a with target ~ a * pred over valid pixels."""
    x, y = _valid_pairs(pred, target, mask)
    den = float(x @ x)
    if x.size < 1 or den <= 0:
        raise ValueError(f"scale_only: need a valid non-zero pred pixel, got {x.size} valid pixels")
    return float(x @ y) / den


def trimmed_scale_shift_stats(pred: np.ndarray, target: np.ndarray, mask: np.ndarray | None = None,
                              tau: float = 0.1) -> TrimmedFit:
    """The paper's residual-trimmed fit (Sec. 4.1) with its statistics.

    1. least squares on Omega_s; 2. r = |a0 pred + b0 - target|; 3. keep
    r <= Q_{1-tau}(r) (numpy's linear quantile); 4. least squares on the kept set.
    tau = 0 reproduces :func:`scale_shift`. tau must be in [0, 1).
    """
    if not 0.0 <= tau < 1.0:
        raise ValueError(f"tau: {tau} is outside the allowed range [0, 1)")
    x, y = _valid_pairs(pred, target, mask)
    a0, b0 = _lstsq_ab(x, y, "trimmed_scale_shift")
    r = np.abs(a0 * x + b0 - y)
    q = float(np.quantile(r, 1.0 - tau))
    keep = r <= q
    a, b = _lstsq_ab(x[keep], y[keep], "trimmed_scale_shift (after trimming)")
    return TrimmedFit(a, b, float(keep.mean()), q, int(x.size))


def trimmed_scale_shift(pred: np.ndarray, target: np.ndarray, mask: np.ndarray | None = None,
                        tau: float = 0.1) -> tuple[float, float]:
    """(a, b) of :func:`trimmed_scale_shift_stats`."""
    fit = trimmed_scale_shift_stats(pred, target, mask, tau)
    return fit.a, fit.b


# --------------------------------------------------------------------------- points


def truncated_l1_objective(pred: np.ndarray, gt: np.ndarray, weight: np.ndarray, scale: float,
                           shift: np.ndarray, trunc: float | None) -> float:
    """sum_i min(trunc, w_i * ||s p_i + t - q_i||_1) (per-coordinate truncation, as MoGe)."""
    r = np.abs(scale * pred + shift - gt) * weight[:, None]
    if trunc is not None:
        r = np.minimum(r, trunc)
    return float(r.sum())


def _best_scale_1d(x: np.ndarray, y: np.ndarray, w: np.ndarray, trunc: float | None) -> tuple[float, float]:
    """min_s sum_k min(trunc, w_k |s x_k - y_k|) over the breakpoints s = y_k / x_k."""
    keep = (w > 0) & (x != 0)
    x, y, w = x[keep], y[keep], w[keep]
    if x.size == 0:
        return 0.0, np.inf
    sgn = np.sign(x)
    x, y = x * sgn, y * sgn
    wx = w * x
    a = y / x
    if trunc is None:
        # Weighted median of y/x with weights w*x (convex case).
        order = np.argsort(a, kind="stable")
        c = np.cumsum(wx[order])
        k = int(np.searchsorted(c, 0.5 * c[-1], side="left"))
        s = float(a[order][k])
    else:
        # Derivative at s: 2 Q_A(s) - Q_B(s) - Q_C(s), Q_X(s) = sum of wx over X_k < s.
        lo, hi = (w * y - trunc) / wx, (w * y + trunc) / wx
        cand = np.unique(a)
        def q(v: np.ndarray, side: str) -> np.ndarray:
            o = np.argsort(v, kind="stable")
            cs = np.concatenate([[0.0], np.cumsum(wx[o])])
            return cs[np.searchsorted(v[o], cand, side=side)]
        left = 2 * q(a, "left") - q(lo, "left") - q(hi, "left")
        right = 2 * q(a, "right") - q(lo, "right") - q(hi, "right")
        minima = cand[(left < 0) & (right >= 0)]
        if minima.size == 0:
            minima = cand[:1]
        vals = np.minimum(trunc, w[None] * np.abs(minima[:, None] * x[None] - y[None])).sum(-1)
        s = float(minima[int(np.argmin(vals))])
    obj = np.abs(s * x - y) * w
    if trunc is not None:
        obj = np.minimum(obj, trunc)
    return s, float(obj.sum())


def _align_anchored(p: np.ndarray, q: np.ndarray, w: np.ndarray, shift: str,
                    trunc: float | None) -> tuple[float, np.ndarray]:
    best = (np.inf, 0.0, np.zeros(3))
    mask3 = np.array([0.0, 0.0, 1.0]) if shift == "z" else np.ones(3)
    for j in np.flatnonzero(w > 0):
        pa, qa = p[j] * mask3, q[j] * mask3
        s, obj = _best_scale_1d((p - pa).ravel(), (q - qa).ravel(), np.repeat(w, 3), trunc)
        if obj < best[0]:
            best = (obj, s, qa - s * pa)
    return best[1], best[2]


def _wls(p: np.ndarray, q: np.ndarray, omega: np.ndarray, tmask: np.ndarray) -> tuple[float, np.ndarray]:
    """Weighted LS for (s, t) with t_c free where tmask, else 0 (centre per coordinate)."""
    sw = np.maximum(omega.sum(0), 1e-30)
    mp = (omega * p).sum(0) / sw * tmask
    mq = (omega * q).sum(0) / sw * tmask
    pc, qc = p - mp, q - mq
    s = float((omega * pc * qc).sum()) / max(float((omega * pc * pc).sum()), 1e-30)
    return s, (mq - s * mp) * tmask


def _align_irls(p: np.ndarray, q: np.ndarray, w: np.ndarray, shift: str, trunc: float | None,
                iters: int = 30, eps: float = 1e-6) -> tuple[float, np.ndarray]:
    tmask = np.array([0.0, 0.0, 1.0]) if shift == "z" else np.ones(3)
    ww = np.repeat(w[:, None], 3, axis=1)
    omega = ww.copy()
    for _ in range(iters):
        s, t = _wls(p, q, omega, tmask)
        r = np.abs(s * p + t - q) * ww
        rv = r[ww > 0]
        scale = float(rv.mean()) if rv.size and rv.mean() > 0 else 1.0  # as the torch version
        # L1 via reweighting by 1/|r|; truncated terms (r >= trunc) drop out of the fit.
        omega = ww / np.maximum(r, max(eps * scale, 1e-12))
        if trunc is not None:
            omega = np.where(r < trunc, omega, 0.0)
    return _wls(p, q, omega, tmask)


def align_points_scale_shift(pred: np.ndarray, gt: np.ndarray, weight: np.ndarray, trunc: float | None = 1.0,
                             shift: ShiftMode = "xyz", solver: Solver = "anchored") -> tuple[float, np.ndarray]:
    """Scale s and translation t (3,) minimising the truncated weighted L1 of s p + t - q.

    pred, gt: (N, 3) points; weight: (N,) >= 0 (0 = excluded), e.g. 1/z.
    shift "xyz" frees all of t, "z" only t_z. Returns (s, t); s = 0, t = 0 when
    no point has positive weight (caller treats s <= 0 as "alignment failed").
    """
    if shift not in SHIFT_MODES:
        raise ValueError(f"shift: unknown mode {shift!r}; valid: {', '.join(SHIFT_MODES)}")
    p, q, w = (np.asarray(v, dtype=np.float64) for v in (pred, gt, weight))
    if p.shape != q.shape or p.ndim != 2 or p.shape[1] != 3 or w.shape != p.shape[:1]:
        raise ValueError(f"align_points_scale_shift: expected (N,3),(N,3),(N,), got {p.shape},{q.shape},{w.shape}")
    w = np.where(np.isfinite(p).all(1) & np.isfinite(q).all(1) & np.isfinite(w), np.maximum(w, 0.0), 0.0)
    p, q = np.where(w[:, None] > 0, p, 0.0), np.where(w[:, None] > 0, q, 0.0)
    if not (w > 0).any():
        return 0.0, np.zeros(3)
    solvers = {"anchored": _align_anchored, "irls": _align_irls}
    if solver not in solvers:
        raise ValueError(f"solver: unknown {solver!r}; valid: {', '.join(solvers)}")
    return solvers[solver](p, q, w, shift, trunc)
