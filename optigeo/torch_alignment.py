"""Batched torch twins of ``optigeo.alignment`` (used by the losses and teacher code).

Every solve runs in float32 (or float64 if given) with autocast disabled, so
the losses are bf16-autocast safe. Batched functions never raise on a
degenerate sample: they return a boolean ``ok`` per sample and a documented
fallback value instead (depth fits: a = 1, b = 0; point fits: s = 0, t = 0).
"""

from __future__ import annotations

import torch

from optigeo.alignment import SHIFT_MODES, ShiftMode, Solver

Tensor = torch.Tensor


def _f32(x: Tensor) -> Tensor:
    return x.float() if x.dtype not in (torch.float32, torch.float64) else x


def scale_shift(pred: Tensor, target: Tensor, mask: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor]:
    """Per-sample least squares target ~ a * pred + b.

    pred, target, mask: (B, ...) any trailing shape. Returns a, b, ok: (B,).
    Degenerate samples (< 2 valid pixels or constant pred) get a = 1, b = 0, ok = False.
    """
    with torch.autocast(pred.device.type, enabled=False):
        x, y = _f32(pred).flatten(1), _f32(target).flatten(1)
        m = torch.isfinite(x) & torch.isfinite(y)
        if mask is not None:
            m &= mask.flatten(1).bool()
        return _masked_lstsq(x, y, m)


def _masked_lstsq(x: Tensor, y: Tensor, m: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    mf = m.to(x.dtype)
    n = mf.sum(1)
    x, y = torch.where(m, x, 0), torch.where(m, y, 0)
    mx = (x * mf).sum(1) / n.clamp_min(1)
    my = (y * mf).sum(1) / n.clamp_min(1)
    dx = (x - mx[:, None]) * mf
    var = (dx * dx).sum(1)
    ok = (n >= 2) & (var > 1e-12 * mx.square().clamp_min(1.0) * n)
    a = torch.where(ok, (dx * (y - my[:, None])).sum(1) / torch.where(ok, var, 1), 1.0)
    b = torch.where(ok, my - a * mx, 0.0)
    return a, b, ok


def trimmed_scale_shift(pred: Tensor, target: Tensor, mask: Tensor | None = None,
                        tau: float = 0.1) -> tuple[Tensor, Tensor, Tensor]:
    """Batched residual-trimmed fit (same steps and quantile rule as the numpy version).

    Returns a, b, ok: (B,).
    """
    if not 0.0 <= tau < 1.0:
        raise ValueError(f"tau: {tau} is outside the allowed range [0, 1)")
    with torch.autocast(pred.device.type, enabled=False):
        x, y = _f32(pred).flatten(1), _f32(target).flatten(1)
        m = torch.isfinite(x) & torch.isfinite(y)
        if mask is not None:
            m &= mask.flatten(1).bool()
        a0, b0, ok0 = _masked_lstsq(x, y, m)
        r = (a0[:, None] * x + b0[:, None] - y).abs()
        q = torch.nanquantile(torch.where(m, r, torch.nan), 1.0 - tau, dim=1)
        a, b, ok = _masked_lstsq(x, y, m & (r <= q[:, None]))
        return a, b, ok & ok0


# --------------------------------------------------------------------------- points


def _solve_1d(x: Tensor, y: Tensor, w: Tensor, trunc: float | None, eps: float = 1e-12) -> tuple[Tensor, Tensor, Tensor]:
    """Rows (R, K): argmin_s sum_k min(trunc, w |s x - y|) over breakpoints y/x.

    Returns objective (R,), index of the breakpoint (R,), and scale (R,).
    """
    sgn = torch.where(x < 0, -1.0, 1.0).to(x.dtype)
    x, y = x * sgn, y * sgn
    w = torch.where(x > 0, w, 0)  # zero-x terms cannot move the optimum; drop them
    wx = w * x
    A = torch.where(x > 0, y / x.clamp_min(eps), torch.inf)
    R, K = x.shape
    if trunc is None:
        As, order = A.sort(dim=1)
        c = wx.gather(1, order).cumsum(1)
        k = torch.searchsorted(c, 0.5 * c[:, -1:], side="left").clamp_max(K - 1)
        idx = order.gather(1, k).squeeze(1)
        s = As.gather(1, k).squeeze(1)
        obj = (w * (s[:, None] * x - y).abs()).sum(1)
        return torch.where(torch.isfinite(s), obj, torch.inf), idx, torch.where(torch.isfinite(s), s, 0)
    Bv = torch.where(x > 0, (w * y - trunc) / wx.clamp_min(eps), torch.inf)
    Cv = torch.where(x > 0, (w * y + trunc) / wx.clamp_min(eps), torch.inf)

    def q(v: Tensor, side: str) -> Tensor:
        vs, o = v.sort(dim=1)
        cs = torch.cat([torch.zeros_like(wx[:, :1]), wx.gather(1, o).cumsum(1)], dim=1)
        return cs.gather(1, torch.searchsorted(vs.contiguous(), A.contiguous(), side=side))

    left = 2 * q(A, "left") - q(Bv, "left") - q(Cv, "left")
    right = 2 * q(A, "right") - q(Bv, "right") - q(Cv, "right")
    ext = (left < 0) & (right >= 0) & torch.isfinite(A)
    first = torch.isfinite(A).to(torch.int8).argmax(1)
    ext[torch.arange(R, device=x.device), first] |= ~ext.any(1)
    rows, cols = torch.where(ext)
    vals = torch.empty(rows.shape[0], dtype=x.dtype, device=x.device)
    step = max(1, (1 << 22) // max(K, 1))
    for i in range(0, rows.shape[0], step):
        r_, c_ = rows[i:i + step], cols[i:i + step]
        s_ = A[r_, c_]
        vals[i:i + step] = (w[r_] * (s_[:, None] * x[r_] - y[r_]).abs()).clamp_max(trunc).sum(1)
    vals = torch.where(torch.isfinite(A[rows, cols]), vals, torch.inf)
    obj, pick = _scatter_argmin(vals, rows, R)
    idx = cols[pick.clamp_min(0)]
    s = A.gather(1, idx[:, None]).squeeze(1)
    return obj, idx, torch.where(torch.isfinite(s), s, 0)


def _scatter_argmin(vals: Tensor, group: Tensor, n: int) -> tuple[Tensor, Tensor]:
    """Per group minimum of vals and the position (into vals) of its first occurrence (-1 if empty)."""
    mn = torch.full((n,), torch.inf, dtype=vals.dtype, device=vals.device)
    mn = mn.scatter_reduce(0, group, vals, reduce="amin", include_self=True)
    pos = torch.arange(vals.shape[0], device=vals.device)
    big = torch.full((n,), vals.shape[0], dtype=torch.long, device=vals.device)
    hit = vals == mn[group]
    first = big.scatter_reduce(0, group[hit], pos[hit], reduce="amin", include_self=True)
    return mn, torch.where(first < vals.shape[0], first, -1)


def _align_anchored(p: Tensor, q: Tensor, w: Tensor, shift: str, trunc: float | None) -> tuple[Tensor, Tensor]:
    B, N, _ = p.shape
    m3 = p.new_tensor([0.0, 0.0, 1.0]) if shift == "z" else p.new_ones(3)
    with torch.no_grad():
        ab, aj = torch.where(w > 0)
        pd, qd, wd = p.detach(), q.detach(), w.detach()
        objs, idxs = [], []
        step = max(1, (1 << 21) // (3 * N))
        for i in range(0, ab.shape[0], step):
            b_, j_ = ab[i:i + step], aj[i:i + step]
            x = (pd[b_] - (pd[b_, j_] * m3)[:, None]).flatten(1)
            y = (qd[b_] - (qd[b_, j_] * m3)[:, None]).flatten(1)
            ww = wd[b_][:, :, None].expand(-1, -1, 3).flatten(1)
            o, k, _ = _solve_1d(x, y, ww, trunc)
            objs.append(o)
            idxs.append(k)
        obj = torch.cat(objs) if objs else p.new_zeros(0)
        idx = torch.cat(idxs) if idxs else ab.new_zeros(0)
        _, pick = _scatter_argmin(obj, ab, B)
        ok = pick >= 0
        pick = pick.clamp_min(0)
    if ab.shape[0] == 0:
        return p.new_zeros(B), p.new_zeros(B, 3)
    j = aj[pick]                     # anchor point per sample
    i2, c2 = idx[pick] // 3, idx[pick] % 3
    bi = torch.arange(B, device=p.device)
    m3c = m3[c2]
    num = q[bi, i2, c2] - q[bi, j, c2] * m3c
    den = p[bi, i2, c2] - p[bi, j, c2] * m3c
    s = num / torch.where(den != 0, den, 1.0)
    t = (q[bi, j] - s[:, None] * p[bi, j]) * m3
    return torch.where(ok, s, 0), torch.where(ok[:, None], t, 0)


def _wls(p: Tensor, q: Tensor, omega: Tensor, tmask: Tensor) -> tuple[Tensor, Tensor]:
    sw = omega.sum(1).clamp_min(1e-30)
    mp = (omega * p).sum(1) / sw * tmask
    mq = (omega * q).sum(1) / sw * tmask
    pc, qc = p - mp[:, None], q - mq[:, None]
    den = (omega * pc * pc).sum((1, 2))
    s = (omega * pc * qc).sum((1, 2)) / den.clamp_min(1e-30)
    return s, (mq - s[:, None] * mp) * tmask


def _align_irls(p: Tensor, q: Tensor, w: Tensor, shift: str, trunc: float | None,
                iters: int = 30, eps: float = 1e-6) -> tuple[Tensor, Tensor]:
    tmask = p.new_tensor([0.0, 0.0, 1.0]) if shift == "z" else p.new_ones(3)
    ww = w[:, :, None].expand_as(p).detach()
    omega = ww.clone()
    with torch.no_grad():
        pd, qd = p.detach(), q.detach()
        for _ in range(iters):
            s, t = _wls(pd, qd, omega, tmask)
            r = (s[:, None, None] * pd + t[:, None] - qd).abs() * ww
            # floor keeps 1/|r| finite; its scale only needs the residuals' magnitude, and a
            # masked mean is ~10x cheaper than nanmedian here
            valid = (ww > 0).to(r.dtype)
            scale = (r * valid).sum((1, 2)) / valid.sum((1, 2)).clamp_min(1.0)
            floor = (eps * torch.where(scale > 0, scale, 1.0)).clamp_min(1e-12)
            omega = ww / torch.maximum(r, floor[:, None, None])
            if trunc is not None:
                omega = torch.where(r < trunc, omega, 0)
    # One differentiable weighted-LS step at the converged (detached) weights.
    return _wls(p, q, omega, tmask)


def align_points_scale_shift(pred: Tensor, gt: Tensor, weight: Tensor, trunc: float | None = 1.0,
                             shift: ShiftMode = "xyz", solver: Solver = "irls") -> tuple[Tensor, Tensor, Tensor]:
    """Batched truncated weighted-L1 point alignment: gt ~ s * pred + t.

    pred, gt: (B, N, 3); weight: (B, N) >= 0 (0 = excluded). Returns s (B,),
    t (B, 3), ok (B,) where ok = "some weight > 0 and s > 0"; not-ok samples get
    s = 0, t = 0. Gradients flow to pred (and gt) through s and t.
    """
    if shift not in SHIFT_MODES:
        raise ValueError(f"shift: unknown mode {shift!r}; valid: {', '.join(SHIFT_MODES)}")
    solvers = {"anchored": _align_anchored, "irls": _align_irls}
    if solver not in solvers:
        raise ValueError(f"solver: unknown {solver!r}; valid: {', '.join(solvers)}")
    with torch.autocast(pred.device.type, enabled=False):
        p, q, w = _f32(pred), _f32(gt), _f32(weight)
        fin = torch.isfinite(p).all(-1) & torch.isfinite(q).all(-1) & torch.isfinite(w)
        w = torch.where(fin, w.clamp_min(0), 0)
        p = torch.where(fin[..., None], p, 0)
        q = torch.where(fin[..., None], q, 0)
        s, t = solvers[solver](p, q, w, shift, trunc)
        ok = (w > 0).any(1) & (s > 0) & torch.isfinite(s) & torch.isfinite(t).all(1)
        return torch.where(ok, s, 0), torch.where(ok[:, None], t, 0), ok
