"""Batched torch twins of ``optigeo.geometry`` for training (same conventions).

Point maps are (B, H, W, 3) in the OpenCV camera frame; K is (B, 3, 3) or (3, 3)
in pixels, pixel centres at integer + 0.5. Invalid depth (<= 0 or non-finite)
gives +inf points, exactly like the numpy version.
"""

from __future__ import annotations

import torch

Tensor = torch.Tensor


def pixel_grid(height: int, width: int, device: torch.device | str = "cpu",
               dtype: torch.dtype = torch.float32) -> tuple[Tensor, Tensor]:
    """(u, v) pixel-centre coordinates, each (H, W)."""
    v, u = torch.meshgrid(torch.arange(height, device=device, dtype=dtype) + 0.5,
                          torch.arange(width, device=device, dtype=dtype) + 0.5, indexing="ij")
    return u, v


def depth_to_points(depth: Tensor, K: Tensor) -> Tensor:
    """(B, H, W) z-depth -> (B, H, W, 3) points; invalid depth -> +inf."""
    if depth.ndim != 3:
        raise ValueError(f"depth: expected (B, H, W), got shape {tuple(depth.shape)}")
    B, H, W = depth.shape
    K = K.to(depth.dtype).expand(B, 3, 3)
    u, v = pixel_grid(H, W, depth.device, depth.dtype)
    valid = torch.isfinite(depth) & (depth > 0)
    z = torch.where(valid, depth, 1.0)
    fx, fy, cx, cy, sk = (K[:, 0, 0, None, None], K[:, 1, 1, None, None], K[:, 0, 2, None, None],
                          K[:, 1, 2, None, None], K[:, 0, 1, None, None])
    y = (v - cy) / fy
    x = (u - cx - sk * y) / fx
    pts = torch.stack([x * z, y * z, z], dim=-1)
    return torch.where(valid[..., None], pts, torch.inf)


def points_to_depth(points: Tensor) -> Tensor:
    """(B, H, W, 3) -> (B, H, W) z-depth; non-finite points -> +inf."""
    valid = torch.isfinite(points).all(-1) & (points[..., 2] > 0)
    return torch.where(valid, points[..., 2], torch.inf)


def recover_focal_shift(points: Tensor, mask: Tensor | None = None, iters: int = 20) -> tuple[Tensor, Tensor]:
    """Batched focal (pixels) and z-shift of affine point maps (principal point at the centre).

    Variable projection: for a shift d the best focal is closed form; d is
    refined by Gauss-Newton on the reduced residual (numerical derivative).
    points (B, H, W, 3), mask (B, H, W). Returns focal (B,), shift (B,); runs
    without gradient (use it for evaluation and logging, not as a loss).
    """
    B, H, W, _ = points.shape
    with torch.no_grad(), torch.autocast(points.device.type, enabled=False):
        p = points.double()
        m = torch.isfinite(p).all(-1)
        if mask is not None:
            m &= mask.bool()
        u, v = pixel_grid(H, W, p.device, p.dtype)
        uv = torch.stack([u - W / 2, v - H / 2], dim=-1).expand(B, H, W, 2)
        mf = m.to(p.dtype)[..., None]
        xy = torch.where(m[..., None], p[..., :2], 0)
        z = torch.where(m, p[..., 2], 1.0)

        def reduced(d: Tensor) -> tuple[Tensor, Tensor]:
            q = xy / (z + d[:, None, None]).clamp_min(1e-12)[..., None]
            f = (q * uv * mf).sum((1, 2, 3)) / (q * q * mf).sum((1, 2, 3)).clamp_min(1e-300)
            r = (f[:, None, None, None] * q - uv) * mf
            return f, r.flatten(1)

        zmin = torch.where(m, z, torch.inf).flatten(1).min(1).values
        zrange = (torch.where(m, z, -torch.inf).flatten(1).max(1).values - zmin).clamp_min(1e-6)
        d = (-zmin + 1e-3 * zrange).clamp_min(0)
        for _ in range(iters):
            h = 1e-6 * zrange
            _, r0 = reduced(d)
            _, r1 = reduced(d + h)
            J = (r1 - r0) / h[:, None]
            step = (J * r0).sum(1) / (J * J).sum(1).clamp_min(1e-300)
            d_new = d - step
            # Keep every z + d > 0: a step past the pole -zmin goes halfway to it instead.
            d = torch.where(d_new + zmin > 0, d_new, 0.5 * (d - zmin))
        f, _ = reduced(d)
        return f.to(points.dtype), d.to(points.dtype)
