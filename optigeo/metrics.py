"""Depth and boundary metrics in numpy (no torch).

Valid ground truth is finite and > 0; 0, +inf and NaN are excluded everywhere.
``pred`` and ``gt`` are HxW depth maps in metres (pred may be relative when an
alignment is requested).
"""

from __future__ import annotations

from typing import Callable, Mapping

import numpy as np

from optigeo.alignment import scale_only, scale_shift

DEPTH_KEYS = ("abs_rel", "silog", "rmse", "mae", "delta_1.05", "delta_1.10", "delta_1.25")
_ALIGNERS: dict[str, Callable[[np.ndarray, np.ndarray], tuple[float, float]]] = {
    "scale_shift": lambda p, g: scale_shift(p, g),
    "scale": lambda p, g: (scale_only(p, g), 0.0),
    "none": lambda p, g: (1.0, 0.0),
}


def valid_gt(gt: np.ndarray) -> np.ndarray:
    """Boolean mask of usable ground truth: finite and > 0."""
    gt = np.asarray(gt)
    return np.isfinite(gt) & (gt > 0)


def depth_metrics(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None,
                  align: str = "scale_shift") -> dict[str, float]:
    """abs_rel, silog, rmse (m), mae (m), delta_1.05/1.10/1.25 over valid pixels.

    align: "scale_shift" (least squares a*pred+b), "scale" (least squares a*pred)
    or "none". silog = 100 * std(log pred - log gt); aligned predictions <= 0 are
    clipped to 1e-6 for the log and ratio metrics. Raises ValueError for an
    unknown align or when no valid pixel remains.
    """
    if align not in _ALIGNERS:
        raise ValueError(f"align: unknown {align!r}; valid: {', '.join(_ALIGNERS)}")
    pred, gt = np.asarray(pred, dtype=np.float64), np.asarray(gt, dtype=np.float64)
    if pred.shape != gt.shape:
        raise ValueError(f"pred/gt: shapes differ, {pred.shape} vs {gt.shape}")
    m = valid_gt(gt) & np.isfinite(pred)
    if mask is not None:
        m &= np.asarray(mask, dtype=bool)
    if not m.any():
        raise ValueError("depth_metrics: no valid pixel (mask & finite pred & gt finite > 0)")
    p, g = pred[m], gt[m]
    a, b = _ALIGNERS[align](p, g)
    p = a * p + b
    err = p - g
    pc = np.maximum(p, 1e-6)
    log_d = np.log(pc) - np.log(g)
    ratio = np.maximum(pc / g, g / pc)
    out = {
        "abs_rel": float(np.mean(np.abs(err) / g)),
        "silog": float(100.0 * np.sqrt(max(np.mean(log_d ** 2) - np.mean(log_d) ** 2, 0.0))),
        "rmse": float(np.sqrt(np.mean(err ** 2))),
        "mae": float(np.mean(np.abs(err))),
    }
    for key, thr in (("delta_1.05", 1.05), ("delta_1.10", 1.10), ("delta_1.25", 1.25)):
        out[key] = float(np.mean(ratio < thr))
    return out


def region_metrics(pred: np.ndarray, gt: np.ndarray, masks: Mapping[str, np.ndarray],
                   align: str = "scale_shift", align_mask: np.ndarray | None = None) -> dict[str, dict[str, float]]:
    """Per-region depth metrics, e.g. masks = {"all": m, "transparent": t, "opaque": o}.

    The alignment is fitted once on ``align_mask`` (default: union of all
    regions) and shared by every region, so regions are comparable. A region
    with no valid pixel maps to NaN metrics (reported, not raised).
    """
    if align not in _ALIGNERS:
        raise ValueError(f"align: unknown {align!r}; valid: {', '.join(_ALIGNERS)}")
    pred, gt = np.asarray(pred, dtype=np.float64), np.asarray(gt, dtype=np.float64)
    union = np.zeros(gt.shape, dtype=bool)
    for k, v in masks.items():
        v = np.asarray(v, dtype=bool)
        if v.shape != gt.shape:
            raise ValueError(f"masks[{k!r}]: shape {v.shape} does not match gt {gt.shape}")
        union |= v
    fit = (union if align_mask is None else np.asarray(align_mask, dtype=bool)) & valid_gt(gt) & np.isfinite(pred)
    a, b = _ALIGNERS[align](pred[fit], gt[fit]) if fit.any() else (1.0, 0.0)
    aligned = a * pred + b
    out: dict[str, dict[str, float]] = {}
    for k, v in masks.items():
        region = np.asarray(v, dtype=bool) & valid_gt(gt) & np.isfinite(pred)
        out[k] = depth_metrics(aligned, gt, region, align="none") if region.any() \
            else {key: float("nan") for key in DEPTH_KEYS}
    return out


# --------------------------------------------------------------------------- boundaries


def _fgbg(inv: np.ndarray, ok: np.ndarray, t: float) -> list[np.ndarray]:
    """Depth Pro's four neighbour relations on inverse depth (left, top, right, bottom).

    A pair only counts when both pixels are valid.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        okx, oky = ok[:, 1:] & ok[:, :-1], ok[1:] & ok[:-1]
        return [okx & (inv[:, :-1] / inv[:, 1:] > t), oky & (inv[:-1] / inv[1:] > t),
                okx & (inv[:, 1:] / inv[:, :-1] > t), oky & (inv[1:] / inv[:-1] > t)]


def _f1_at(pred_inv: np.ndarray, gt_inv: np.ndarray, ok_p: np.ndarray, ok_g: np.ndarray, t: float) -> float:
    P, G = _fgbg(pred_inv, ok_p, t), _fgbg(gt_inv, ok_g, t)
    tp = [np.count_nonzero(p & g) for p, g in zip(P, G)]
    r = float(np.mean([k / max(np.count_nonzero(g), 1) for k, g in zip(tp, G)]))
    p = float(np.mean([k / max(np.count_nonzero(pp), 1) for k, pp in zip(tp, P)]))
    return 0.0 if r + p == 0 else 2 * p * r / (p + r)


def boundary_f1(pred: np.ndarray, gt: np.ndarray, t_min: float = 1.05, t_max: float = 1.25, n: int = 10) -> float:
    """Depth Pro's scale-invariant boundary F1 on depth maps (HxW).

    On inverse depth (depth clipped at 1e-6), a neighbour pair is an edge at
    threshold t when one inverse depth exceeds the other by the factor t; per
    direction precision/recall are averaged over the four directions, F1 is
    taken per threshold t in linspace(t_min, t_max, n) and averaged with
    weights t / sum(t). Pairs touching invalid gt (0, inf, NaN) are excluded.
    """
    pred, gt = np.asarray(pred, dtype=np.float64), np.asarray(gt, dtype=np.float64)
    if pred.shape != gt.shape or pred.ndim != 2:
        raise ValueError(f"boundary_f1: expected two HxW arrays of equal shape, got {pred.shape}, {gt.shape}")
    ok = valid_gt(gt)
    ok_p = ok & np.isfinite(pred)
    pred_inv = 1.0 / np.clip(np.where(ok_p, pred, 1.0), 1e-6, None)
    gt_inv = 1.0 / np.clip(np.where(ok, gt, 1.0), 1e-6, None)
    ts = np.linspace(t_min, t_max, n)
    weights = ts / ts.sum()
    return float(sum(w * _f1_at(pred_inv, gt_inv, ok_p, ok, t) for w, t in zip(weights, ts)))


def boundary_f1_radius(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None, radius: int = 1) -> float:
    """MoGe's radius-r boundary F1 (used for the suppl. boundary ablation).

    For every valid centre pixel c and valid neighbour n within a disk of
    radius r: label(n) = depth(n) / depth(c) > 1 + t, for t in
    linspace(0.05, 0.25, 10); F1 of pred vs gt labels over all (c, n) pairs,
    averaged with weights t / sum(t). Centres closer than r to the border are skipped.
    """
    if not (isinstance(radius, int) and radius >= 1):
        raise ValueError(f"radius: {radius!r} must be an int >= 1")
    pred, gt = np.asarray(pred, dtype=np.float64), np.asarray(gt, dtype=np.float64)
    if pred.shape != gt.shape or pred.ndim != 2:
        raise ValueError(f"boundary_f1_radius: expected two HxW arrays of equal shape, got {pred.shape}, {gt.shape}")
    m = valid_gt(gt) & np.isfinite(pred) & (pred > 0)
    if mask is not None:
        m &= np.asarray(mask, dtype=bool)
    H, W = gt.shape
    r = radius
    if H <= 2 * r or W <= 2 * r:
        raise ValueError(f"boundary_f1_radius: image {H}x{W} too small for radius {r}")
    pz, gz = np.where(m, pred, 1.0), np.where(m, gt, 1.0)
    ts = np.linspace(0.05, 0.25, 10)
    tp, n_pred, n_gt = np.zeros(10), np.zeros(10), np.zeros(10)
    cen = (slice(r, H - r), slice(r, W - r))
    for di in range(-r, r + 1):
        for dj in range(-r, r + 1):
            if di * di + dj * dj > r * r + 1e-5 or (di == 0 and dj == 0):
                continue
            nb = (slice(r + di, H - r + di), slice(r + dj, W - r + dj))
            ok = m[cen] & m[nb]
            pr, gr = pz[nb] / pz[cen], gz[nb] / gz[cen]
            for k, t in enumerate(ts):
                lp, lg = ok & (pr > 1 + t), ok & (gr > 1 + t)
                tp[k] += np.count_nonzero(lp & lg)
                n_pred[k] += np.count_nonzero(lp)
                n_gt[k] += np.count_nonzero(lg)
    prec = tp / np.maximum(n_pred, 1e-12)
    rec = tp / np.maximum(n_gt, 1e-12)
    f1 = 2 * prec * rec / np.maximum(prec + rec, 1e-12)
    return float((ts * f1).sum() / ts.sum())
