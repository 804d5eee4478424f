"""OptiGeo training losses (suppl. "Detailed Loss Design"), torch, batched.

Inputs are (B, H, W, 3) camera-frame point maps and (B, H, W) masks. Every
term is computed in float32 with autocast off (bf16-autocast safe), returns a
per-sample (B,) loss, and is finite with zero gradient on empty masks.

Terms: global affine-invariant point loss (1/z weights, alignment at 48x48),
multi-scale local sphere-patch losses (levels 4/16/64, i.e. alpha = 1/4,
1/16, 1/64; alignment 24/12/6; 16/256/4096 patches), normal, edge and mask
losses, and a metric scale loss for models with a scale head (MoGe-2 style);
``total_loss`` combines them with the label-type weight table.

Normal and edge terms follow MoGe's reference normalisation: angles clamped to
[1, 90] deg (normal) / [0.1, 90] deg (edge), Huber-smoothed at 3 deg, and the
sums divided by 4 * max(H, W) (four triangle normals per quad) and
2 * max(H, W) (two edge directions). Without it the edge term is ~500x
heavier at 192x256 and dominates the total even on millimetre noise. The
means run over valid pixels (MoGe averages over all pixels; identical on
dense labels).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Literal, Mapping, Sequence

import torch
import torch.nn.functional as F

from optigeo.alignment import SHIFT_MODES, SOLVERS
from optigeo.torch_alignment import align_points_scale_shift

Tensor = torch.Tensor
LEVELS = (4, 16, 64)


@dataclass(frozen=True)
class TermWeights:
    """Weights (lambda) of one label type; local_L weights the level-L patch loss;
    `transparent` multiplies the global term's error on transparent-object pixels (ours,
    not the paper's: 1 is its loss; for labels whose glass depth is the truth).
    `confidence` (ours; 0 = off, the paper's mask): a relative depth error, |z - z_gt| / z_gt
    of the model's own depth as predicted (detached, metric for a metric model), above
    which a labelled pixel is a mask negative: the mask then says where the depth can be
    trusted, and a pixel it does not trust is unknown in the loop, which clears nothing in
    Nav2's costmap, instead of a wrong far return that clears a pane marked before. For
    labels that are the truth."""

    global_: float = 1.0
    local_4: float = 1.0
    local_16: float = 1.0
    local_64: float = 1.0
    normal: float = 0.1
    edge: float = 1.0
    mask: float = 0.1
    metric: float = 1.0  # metric scale loss; used only by models with a scale head
    transparent: float = 1.0
    confidence: float = 0.0

    def __post_init__(self) -> None:
        for k, v in self.__dict__.items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"TermWeights.{k}: {v!r} must be a finite number >= 0")

    def local(self, level: int) -> float:
        return {4: self.local_4, 16: self.local_16, 64: self.local_64}[level]


# Suppl. eq. (relative_weights_sup). "sensor" (raw depth-sensor labels) is treated like
# lidar (coarse only); "rehabilitated" (aligned teacher depth, dense but teacher-smoothed)
# like sfm. These two mappings are our choice; the paper only lists the first three.
# The last column (metric scale, MoGe-2) is on for labels in metres (simulated
# synthetic, lidar, sensor, and rehabilitated labels aligned to a sensor) and off
# for sfm, whose scale is arbitrary.
DEFAULT_WEIGHTS: Mapping[str, TermWeights] = MappingProxyType({
    "synthetic": TermWeights(1, 1, 1, 1, 0.1, 1, 0.1, 1),
    "sfm": TermWeights(1, 1, 1, 0, 0.1, 1, 0.1, 0),
    "lidar": TermWeights(1, 1, 0, 0, 0, 0, 0, 1),
    "sensor": TermWeights(1, 1, 0, 0, 0, 0, 0, 1),
    "rehabilitated": TermWeights(1, 1, 1, 0, 0.1, 1, 0.1, 1),
})


def override_weights(overrides: Mapping[str, Mapping[str, float]]) -> dict[str, TermWeights]:
    """DEFAULT_WEIGHTS with the given terms changed: {"rehabilitated": {"edge": 0}} turns off
    one term of one row and keeps the rest of that row (an unlisted field keeps the row's
    default, not TermWeights' own: "rehabilitated" has no level-64 term unless asked). A
    label type outside DEFAULT_WEIGHTS starts from TermWeights()."""
    out = dict(DEFAULT_WEIGHTS)
    for label_type, terms in overrides.items():
        try:
            out[label_type] = replace(DEFAULT_WEIGHTS.get(label_type, TermWeights()), **terms)
        except TypeError as exc:
            raise ValueError(f"loss.weights[{label_type!r}]: {exc}") from None
    return out


# MoGe's angle clamps (radians): below the floor the gradient is zero (noise tolerance),
# above 90 deg a reversed vector costs what a perpendicular one does.
NORMAL_ANGLE_RANGE = (math.radians(1.0), math.radians(90.0))
EDGE_ANGLE_RANGE = (math.radians(0.1), math.radians(90.0))


@dataclass(frozen=True)
class LossConfig:
    """Loss settings; defaults follow the supplement.

    global_align_resolution: side of the low-res grid for the global alignment.
    local_align_resolutions / local_num_patches: per level (4, 16, 64).
    trunc: truncation of the weighted L1 alignment residual (units of the weight-
        normalised residual: relative depth error globally, patch radii locally).
    global_shift: "z" (MoGe: scale + z shift, keeps the camera model) or "xyz".
    solver: "irls" (O(n), default) or "anchored" (MoGe's O(n^2) search).
    min_patch_points: patches with fewer valid points are dropped.
    mask_loss: "bce" (on logits) or "l2" (suppl. eq. on sigmoid probabilities).
    angle_beta_deg: Huber transition of the normal/edge angle losses.
    weights: label type -> TermWeights.
    """

    global_align_resolution: int = 48
    local_align_resolutions: tuple[int, int, int] = (24, 12, 6)
    local_num_patches: tuple[int, int, int] = (16, 256, 4096)
    trunc: float = 1.0
    global_shift: Literal["z", "xyz"] = "z"
    solver: Literal["irls", "anchored"] = "irls"
    min_patch_points: int = 8
    mask_loss: Literal["bce", "l2"] = "bce"
    angle_beta_deg: float = 3.0
    weights: Mapping[str, TermWeights] = field(default_factory=lambda: DEFAULT_WEIGHTS)

    def __post_init__(self) -> None:
        if not (isinstance(self.global_align_resolution, int) and 2 <= self.global_align_resolution <= 512):
            raise ValueError(f"LossConfig.global_align_resolution: {self.global_align_resolution!r} not an int in [2, 512]")
        for name in ("local_align_resolutions", "local_num_patches"):
            v = getattr(self, name)
            if len(v) != 3 or not all(isinstance(x, int) and x >= 1 for x in v):
                raise ValueError(f"LossConfig.{name}: {v!r} must be 3 ints >= 1 (levels 4, 16, 64)")
        if not (math.isfinite(self.trunc) and self.trunc > 0):
            raise ValueError(f"LossConfig.trunc: {self.trunc!r} must be > 0")
        if self.global_shift not in SHIFT_MODES:
            raise ValueError(f"LossConfig.global_shift: {self.global_shift!r}; valid: {', '.join(SHIFT_MODES)}")
        if self.solver not in SOLVERS:
            raise ValueError(f"LossConfig.solver: {self.solver!r}; valid: {', '.join(SOLVERS)}")
        if not (isinstance(self.min_patch_points, int) and self.min_patch_points >= 2):
            raise ValueError(f"LossConfig.min_patch_points: {self.min_patch_points!r} must be an int >= 2")
        if self.mask_loss not in ("bce", "l2"):
            raise ValueError(f"LossConfig.mask_loss: {self.mask_loss!r}; valid: bce, l2")
        if not 0 < self.angle_beta_deg <= 90:
            raise ValueError(f"LossConfig.angle_beta_deg: {self.angle_beta_deg!r} not in (0, 90]")
        for k, v in self.weights.items():
            if not isinstance(v, TermWeights):
                raise ValueError(f"LossConfig.weights[{k!r}]: expected TermWeights, got {type(v).__name__}")

    def term_weights(self, label_type: str) -> TermWeights:
        if label_type not in self.weights:
            raise ValueError(f"label_type: unknown {label_type!r}; valid: {', '.join(self.weights)}")
        return self.weights[label_type]


# --------------------------------------------------------------------------- helpers


def _prepare(gt: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
    """Valid mask (given & finite & z > 0) and gt with invalid entries set to 1 (no inf * 0)."""
    m = mask.bool() & torch.isfinite(gt).all(-1) & (gt[..., 2] > 0)
    return m, torch.where(m[..., None], gt, 1.0)


def _grid_index(n: int, res: int, device: torch.device) -> Tensor:
    """Nearest-neighbour indices of a res-cell grid over n pixels (cell centres)."""
    res = min(res, n)
    return ((torch.arange(res, device=device) + 0.5) * n / res).long().clamp_max(n - 1)


def _smooth(x: Tensor, beta: float) -> Tensor:
    return torch.where(x < beta, 0.5 * x * x / beta, x - 0.5 * beta)


def _angle(a: Tensor, b: Tensor) -> Tensor:
    """Angle (rad) between (..., 3) vectors, gradient-safe at zero and at equality."""
    a = a / a.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    b = b / b.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    c = torch.linalg.cross(a, b, dim=-1)
    return torch.atan2(c.square().sum(-1).add(1e-20).sqrt(), (a * b).sum(-1))


def _masked_mean(x: Tensor, m: Tensor, dims: tuple[int, ...]) -> Tensor:
    mf = m.to(x.dtype)
    return (x * mf).sum(dims) / mf.sum(dims).clamp_min(1.0)


# --------------------------------------------------------------------------- terms


def global_loss(pred: Tensor, gt: Tensor, mask: Tensor, cfg: LossConfig,
                pixel_weight: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """Global affine-invariant loss (suppl. eq. global_loss_sup), per sample (B,); the
    error of each pixel times `pixel_weight` (B, H, W) when given.

    Also returns the global scale s* (B,, detached; 0 where alignment failed).
    """
    m, gt = _prepare(gt, mask)
    B, H, W, _ = pred.shape
    ii, jj = _grid_index(H, cfg.global_align_resolution, pred.device), _grid_index(W, cfg.global_align_resolution, pred.device)
    p_lr, q_lr, m_lr = pred[:, ii][:, :, jj], gt[:, ii][:, :, jj], m[:, ii][:, :, jj]
    w = m_lr.float() / q_lr[..., 2].clamp_min(1e-2)
    s, t, ok = align_points_scale_shift(p_lr.flatten(1, 2), q_lr.flatten(1, 2), w.flatten(1), cfg.trunc,
                                        cfg.global_shift, cfg.solver)
    # A degenerate prediction (e.g. collapsed to a constant) has no affine fit; it must
    # not escape the loss, so such samples are compared at the ratio of mean norms.
    norm_ratio = (_masked_mean(gt.norm(dim=-1), m, (1, 2))
                  / _masked_mean(pred.detach().float().norm(dim=-1), m, (1, 2)).clamp_min(1e-6))
    s = torch.where(ok, s, norm_ratio.to(s.dtype))
    t = torch.where(ok[:, None], t, torch.zeros_like(t))
    aligned = s[:, None, None, None] * pred + t[:, None, None, :]
    weight = 1.0 / gt[..., 2].clamp_min(1e-5)
    # Cap very near points (MoGe): 10x the mean weight.
    weight = weight.clamp_max(10.0 * _masked_mean(weight, m, (1, 2))[:, None, None])
    err = ((aligned - gt).abs().sum(-1) * weight)
    if pixel_weight is not None:
        err = err * pixel_weight
    loss = _masked_mean(err, m, (1, 2))
    return loss, torch.where(ok, s, torch.zeros_like(s)).detach()


def patch_radius(z: Tensor, focal: Tensor | float, height: int, width: int, level: int) -> Tensor:
    """Sphere radius of a level-`level` patch (suppl. eq. radius_sup), metres.

    r = alpha * z * sqrt(W^2 + H^2) / (2 f) with alpha = 1 / level; z (any shape)
    the anchor depth in metres, focal in pixels (broadcast against z).
    """
    return z * math.hypot(height, width) / (2.0 * focal * level)


def local_loss(pred: Tensor, gt: Tensor, mask: Tensor, focal: Tensor, level: int, cfg: LossConfig,
               global_scale: Tensor | None = None, generator: torch.Generator | None = None) -> Tensor:
    """Sphere-patch loss of one level (suppl. eq. local_loss_sup), per sample (B,).

    Anchors are drawn uniformly from valid pixels; patch radius `patch_radius`;
    focal (B,) in pixels. Each point's error is weighted by 1/z_i.
    """
    if level not in LEVELS:
        raise ValueError(f"level: {level!r}; valid: {', '.join(map(str, LEVELS))}")
    k = LEVELS.index(level)
    res, n_patch = cfg.local_align_resolutions[k], cfg.local_num_patches[k]
    m, gt = _prepare(gt, mask)
    B, H, W, _ = pred.shape
    dev = pred.device
    diag = math.hypot(H, W)
    r2d = max(1, math.ceil(0.5 * diag / level))
    # Anchors: uniform over valid pixels (an empty sample draws anywhere; its patches are dropped).
    probs = m.flatten(1).float()
    probs = torch.where(probs.sum(1, keepdim=True) > 0, probs, torch.ones_like(probs))
    anchor = torch.multinomial(probs, n_patch, replacement=True, generator=generator)   # (B, P)
    ai, aj = anchor // W, anchor % W
    off = torch.arange(-r2d, r2d + 1, device=dev)
    pi = ai[..., None, None] + off[:, None]                                             # (B, P, S, 1)
    pj = aj[..., None, None] + off[None, :]                                             # (B, P, 1, S)
    inside = (pi >= 0) & (pi < H) & (pj >= 0) & (pj < W)
    flat = (pi.clamp(0, H - 1) * W + pj.clamp(0, W - 1)).flatten(2)                     # (B, P, S*S)
    inside = inside.flatten(2)
    bidx = torch.arange(B, device=dev)[:, None, None]
    gp, pp, mp = gt.flatten(1, 2)[bidx, flat], pred.flatten(1, 2)[bidx, flat], m.flatten(1)[bidx, flat]
    ga = gt.flatten(1, 2)[torch.arange(B, device=dev)[:, None], anchor]                 # (B, P, 3)
    radius = patch_radius(ga[..., 2], focal[:, None], H, W, level)                      # (B, P)
    pm = inside & mp & ((gp - ga[:, :, None]).norm(dim=-1) <= radius[..., None])
    pm &= m.flatten(1).gather(1, anchor)[..., None]
    # Alignment on a res x res sub-grid of the window.
    side = 2 * r2d + 1
    sub = _grid_index(side, res, dev)
    sub = (sub[:, None] * side + sub[None, :]).flatten()
    w_lr = pm[..., sub].float() / radius[..., None].clamp_min(1e-6)
    s, t, ok = align_points_scale_shift(pp[..., sub, :].flatten(0, 1), gp[..., sub, :].flatten(0, 1),
                                        w_lr.flatten(0, 1), cfg.trunc, "xyz", cfg.solver)
    s, t, ok = s.view(B, n_patch), t.view(B, n_patch, 3), ok.view(B, n_patch)
    valid = ok & (pm.sum(-1) >= cfg.min_patch_points) & (pm[..., sub].sum(-1) >= 2)
    if global_scale is not None:
        ratio = s / global_scale.clamp_min(1e-12)[:, None]
        valid &= (global_scale[:, None] > 0) & (ratio > 0.1) & (ratio < 10.0)
    aligned = s[..., None, None] * pp + t[..., None, :]
    err = (aligned - gp).abs().sum(-1) / gp[..., 2].clamp_min(1e-5)
    per_patch = _masked_mean(err, pm, (2,))                                              # (B, P)
    return _masked_mean(per_patch, valid, (1,))


def _clamped_angle_loss(a: Tensor, b: Tensor, angle_range: tuple[float, float], beta: float) -> Tensor:
    return _smooth(_angle(a, b).clamp(*angle_range), beta)


def normal_loss(pred: Tensor, gt: Tensor, mask: Tensor, beta_deg: float = 3.0) -> Tensor:
    """Normal consistency (suppl. eq. normal_loss_sup, MoGe's normalisation), (B,).

    Each pixel quad gives four triangle normals (one per corner, from its two
    neighbours in the quad); a triangle counts when its three corners are valid.
    Per triangle kind: mean over valid triangles of smooth(clamp(angle, 1..90 deg));
    the four means are summed and divided by 4 * max(H, W).
    """
    m, gt = _prepare(gt, mask)
    H, W = pred.shape[1:3]
    beta = math.radians(beta_deg)

    def corners(x: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        return x[:, :-1, :-1], x[:, :-1, 1:], x[:, 1:, 1:], x[:, 1:, :-1]   # clockwise from top-left

    cp, cg, cm = corners(pred), corners(gt), corners(m)
    total = pred.new_zeros(pred.shape[0])
    for k in range(4):  # corner k with its clockwise (k+1) and counter-clockwise (k-1) neighbours
        nxt, prv = (k + 1) % 4, (k - 1) % 4
        n_pred = torch.linalg.cross(cp[nxt] - cp[k], cp[prv] - cp[k], dim=-1)
        n_gt = torch.linalg.cross(cg[nxt] - cg[k], cg[prv] - cg[k], dim=-1)
        tri = cm[k] & cm[nxt] & cm[prv]
        total = total + _masked_mean(_clamped_angle_loss(n_pred, n_gt, NORMAL_ANGLE_RANGE, beta), tri, (1, 2))
    return total / (4 * max(H, W))


def edge_loss(pred: Tensor, gt: Tensor, mask: Tensor, beta_deg: float = 3.0) -> Tensor:
    """Edge-direction loss (suppl. eq. edge_loss_sup, MoGe's normalisation), (B,).

    Mean over valid neighbour pairs of smooth(clamp(angle, 0.1..90 deg)) between
    predicted and true difference vectors, horizontal plus vertical, divided by
    2 * max(H, W).
    """
    m, gt = _prepare(gt, mask)
    H, W = pred.shape[1:3]
    beta = math.radians(beta_deg)
    mx = m[:, :, :-1] & m[:, :, 1:]
    my = m[:, :-1] & m[:, 1:]
    lx = _clamped_angle_loss(pred[:, :, :-1] - pred[:, :, 1:], gt[:, :, :-1] - gt[:, :, 1:], EDGE_ANGLE_RANGE, beta)
    ly = _clamped_angle_loss(pred[:, :-1] - pred[:, 1:], gt[:, :-1] - gt[:, 1:], EDGE_ANGLE_RANGE, beta)
    return (_masked_mean(lx, mx, (1, 2)) + _masked_mean(ly, my, (1, 2))) / (2 * max(H, W))


def mask_loss(logits: Tensor, positive: Tensor, negative: Tensor, kind: str = "bce") -> Tensor:
    """Reliability-mask loss on known pixels only (suppl. eq. mask_loss_sup), (B,).

    positive: (B, H, W) the label has geometry; negative: the label says "no
    surface" (sky, +inf). Pixels that are neither (holes: NaN, 0 = no return)
    are unknown and ignored, so a sparse label never teaches "nothing here".
    kind: "bce" on logits, or "l2" on sigmoid probabilities (the paper's form).
    """
    pos, neg = positive.bool(), negative.bool() & ~positive.bool()
    y = pos.float()
    kinds = {"bce": lambda: F.binary_cross_entropy_with_logits(logits, y, reduction="none"),
             "l2": lambda: (torch.sigmoid(logits) - y).square()}
    if kind not in kinds:
        raise ValueError(f"mask loss kind: {kind!r}; valid: {', '.join(kinds)}")
    return _masked_mean(kinds[kind](), pos | neg, (1, 2))


def metric_scale_loss(log_scale: Tensor, global_scale: Tensor) -> Tensor:
    """MoGe-2 metric scale loss: squared log error of the predicted scale, (B,).

    log_scale: (B,) the scale head's output; the predicted points already carry
    exp(log_scale). global_scale: (B,) the global alignment scale s* of those
    points to the label (0 = alignment failed: loss 0). The target log-scale is
    log(s*) + log_scale (detached), i.e. the scale that makes s* = 1, so only the
    scale head is pulled, by log(s*) per step.
    """
    valid = global_scale > 0
    target = torch.where(valid, global_scale.clamp_min(1e-12).log(), 0.0) + log_scale.detach()
    return torch.where(valid, (log_scale - target).square(), torch.zeros_like(log_scale))


def _focal_from(focal_or_K: Tensor | float, B: int, device: torch.device) -> Tensor:
    f = torch.as_tensor(focal_or_K, dtype=torch.float32, device=device)
    if f.ndim >= 2:   # K: (3, 3) or (B, 3, 3); use the geometric mean of fx, fy
        f = (f[..., 0, 0] * f[..., 1, 1]).sqrt()
    f = f.reshape(-1).expand(B) if f.numel() == 1 else f.reshape(B)
    if not bool((f > 0).all()):
        raise ValueError("focal_or_K: focal lengths must be > 0 pixels")
    return f


def total_loss(pred_points: Tensor, pred_mask_logits: Tensor, gt_points: Tensor, gt_mask: Tensor,
               label_type: str | Sequence[str], focal_or_K: Tensor | float, cfg: LossConfig = LossConfig(),
               generator: torch.Generator | None = None, gt_sky: Tensor | None = None,
               log_scale: Tensor | None = None, gt_transparent: Tensor | None = None,
               ) -> tuple[Tensor, dict[str, Tensor]]:
    """Label-type weighted OptiGeo objective (suppl. eq. loss_relative_sup), plus the metric term.

    pred_points, gt_points (B, H, W, 3); pred_mask_logits, gt_mask (B, H, W);
    label_type: one name or one per sample; focal_or_K: focal in pixels (scalar
    or (B,)) or K ((3, 3) or (B, 3, 3)); gt_sky (B, H, W): the label says "no
    surface" there (the mask loss's negatives; None = the labels have none);
    log_scale (B,): a metric model's scale-head output (None = no metric term);
    gt_transparent (B, H, W): transparent-object pixels (TermWeights.transparent).
    Returns (scalar loss, {term: batch-mean, detached}).
    """
    B, H, W, _ = pred_points.shape
    if gt_points.shape != pred_points.shape or gt_mask.shape != (B, H, W) or pred_mask_logits.shape != (B, H, W):
        raise ValueError(f"total_loss: shapes pred {tuple(pred_points.shape)}, logits {tuple(pred_mask_logits.shape)}, "
                         f"gt {tuple(gt_points.shape)}, mask {tuple(gt_mask.shape)} do not match (B,H,W,3)/(B,H,W)")
    if gt_sky is not None and gt_sky.shape != (B, H, W):
        raise ValueError(f"total_loss: gt_sky shape {tuple(gt_sky.shape)} is not (B, H, W) = {(B, H, W)}")
    if log_scale is not None and log_scale.shape != (B,):
        raise ValueError(f"total_loss: log_scale shape {tuple(log_scale.shape)} is not (B,) = {(B,)}")
    types = [label_type] * B if isinstance(label_type, str) else list(label_type)
    if len(types) != B:
        raise ValueError(f"label_type: got {len(types)} names for a batch of {B}")
    tw = [cfg.term_weights(t) for t in types]
    dev = pred_points.device

    def wvec(get) -> Tensor:
        return torch.tensor([get(x) for x in tw], dtype=torch.float32, device=dev)

    with torch.autocast(dev.type, enabled=False):
        pred, gt, logits = pred_points.float(), gt_points.float(), pred_mask_logits.float()
        focal = _focal_from(focal_or_K, B, dev)
        m, _ = _prepare(gt, gt_mask)
        sky = torch.zeros_like(m) if gt_sky is None else gt_sky.bool()
        terms: dict[str, Tensor] = {}
        weighted: dict[str, Tensor] = {}
        pixel_weight = None
        wtr = wvec(lambda x: x.transparent)
        if gt_transparent is not None and bool((wtr != 1).any()):
            pixel_weight = torch.where(gt_transparent.bool(), wtr[:, None, None], 1.0)
        terms["global"], gscale = global_loss(pred, gt, m, cfg, pixel_weight)
        weighted["global"] = wvec(lambda x: x.global_)
        for level in LEVELS:
            wl = wvec(lambda x: x.local(level))
            if bool((wl > 0).any()):
                terms[f"local_{level}"] = local_loss(pred, gt, m, focal, level, cfg, gscale, generator)
                weighted[f"local_{level}"] = wl
        positive, negative = m, sky
        wconf = wvec(lambda x: x.confidence)
        if bool((wconf > 0).any()):
            z, z_gt = pred[..., 2].detach(), gt[..., 2]
            wrong = m & (wconf[:, None, None] > 0) & ((z - z_gt).abs() > wconf[:, None, None] * z_gt)
            positive, negative = m & ~wrong, sky | wrong
        optional = {"normal": lambda: normal_loss(pred, gt, m, cfg.angle_beta_deg),
                    "edge": lambda: edge_loss(pred, gt, m, cfg.angle_beta_deg),
                    "mask": lambda: mask_loss(logits, positive, negative, cfg.mask_loss)}
        if log_scale is not None:
            optional["metric"] = lambda: metric_scale_loss(log_scale.float(), gscale)
        for name, fn in optional.items():
            wt = wvec(lambda x, n=name: getattr(x, n))
            if bool((wt > 0).any()):
                terms[name], weighted[name] = fn(), wt
        total = sum((weighted[k] * terms[k]).mean() for k in terms)
        logs = {k: v.detach().mean() for k, v in terms.items()}
        logs["total"] = total.detach()
        return total, logs
